//! The coordinator's gRPC contract against misbehaving clients, in process
//! over loopback: replayed, out-of-order, malformed and foreign chunks get
//! the right status and store nothing; completion needs every sample; a
//! caller without an attempt's secret changes nothing of it; the health
//! service answers SERVING.

use std::time::Duration;

use granflux_coordinator::CoordinatorConfig;
use granflux_proto::v1 as pb;
use granflux_proto::v1::sweeps_client::SweepsClient;
use granflux_proto::v1::workers_client::WorkersClient;
use tonic::Code;
use tonic::transport::Channel;

struct Server {
    url: String,
    stop: tokio::sync::watch::Sender<bool>,
    handle: tokio::task::JoinHandle<()>,
    _dir: tempfile::TempDir,
}

async fn start() -> Server {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().to_path_buf();
    start_with(CoordinatorConfig::default(), dir, data).await
}

/// A coordinator with `cfg` on `data` (kept alive with `dir`).
async fn start_with(cfg: CoordinatorConfig, dir: tempfile::TempDir, data: std::path::PathBuf) -> Server {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    let (stop, mut rx) = tokio::sync::watch::channel(false);
    let handle = tokio::spawn(async move {
        granflux_coordinator::serve(&data, cfg, listener, async move {
            let _ = rx.changed().await;
        })
        .await
        .unwrap();
    });
    // Wait until it answers.
    for _ in 0..100 {
        if Channel::from_shared(url.clone()).unwrap().connect().await.is_ok() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    Server { url, stop, handle, _dir: dir }
}

const SWEEP: &str =
    "name = \"g\"\ntau = 1.0\nseeds = 2\nrelax = 0.0\n[[scan]]\nengine = \"md\"\nalpha = [0.9]\nn = [100]\n";

thread_local! {
    /// The secret of each attempt this test leased (a worker shows it with
    /// every call for the attempt), so the helpers below carry it. Per test
    /// thread: every test has its own server, whose attempt ids start at 1.
    static SECRETS: std::cell::RefCell<std::collections::HashMap<u64, Vec<u8>>> = Default::default();
}

fn secret(attempt: u64) -> Vec<u8> {
    SECRETS.with(|s| s.borrow().get(&attempt).cloned().unwrap_or_default())
}

thread_local! {
    /// The credential of each worker this test registered.
    static WORKERS: std::cell::RefCell<std::collections::HashMap<u64, Vec<u8>>> = Default::default();
}

fn credential(worker: u64) -> Vec<u8> {
    WORKERS.with(|s| s.borrow().get(&worker).cloned().unwrap_or_default())
}

/// Registers a one-slot worker; returns its id (its credential is kept for
/// [`lease_as`]).
async fn register(client: &mut WorkersClient<Channel>) -> u64 {
    let reg = client
        .register_worker(pb::RegisterWorkerRequest { hostname: "t".into(), slots: 1, version: "t".into() })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(reg.worker_secret.len(), 16, "a 128-bit credential");
    WORKERS.with(|s| s.borrow_mut().insert(reg.worker_id, reg.worker_secret));
    reg.worker_id
}

/// Leases a job as `worker` (with its credential), keeping the attempt's
/// secret for the helpers.
async fn lease_as(client: &mut WorkersClient<Channel>, worker: u64) -> Result<pb::LeaseJobReply, tonic::Status> {
    let req = pb::LeaseJobRequest { worker_id: worker, worker_secret: credential(worker) };
    let lease = client.lease_job(req).await?.into_inner();
    SECRETS.with(|s| s.borrow_mut().insert(lease.attempt_id, lease.attempt_secret.clone()));
    Ok(lease)
}

/// The test's sample number `k` of any run (the same whatever the chunks).
fn sample_value(k: u64) -> f64 {
    (k as f64).sin()
}

/// The digest of the samples `from..to` that [`chunk`] sends.
fn digest(from: u64, to: u64) -> Vec<u8> {
    let samples: Vec<_> = (from..to)
        .map(|k| granflux_engine::Sample {
            tau: k as f64 * 0.1,
            w_re: sample_value(k),
            w_im: sample_value(k),
            wy_re: sample_value(k),
            wy_im: sample_value(k),
            temperature: 1.0,
            collisions: 0,
            momentum: 0.0,
            modes: Default::default(),
        })
        .collect();
    granflux_proto::wire::SampleDigest::of(&samples).to_vec()
}

fn chunk(attempt: u64, seq: u64, first: u64, len: usize) -> pb::Chunk {
    let x: Vec<f64> = (0..len).map(|k| sample_value(first + k as u64)).collect();
    pb::Chunk {
        attempt_id: attempt,
        attempt_secret: secret(attempt),
        seq,
        first_sample: first,
        tau: (0..len).map(|k| (first as usize + k) as f64 * 0.1).collect(),
        w_re: x.clone(),
        w_im: x.clone(),
        wy_re: x.clone(),
        wy_im: x,
        temperature: vec![1.0; len],
        collisions: vec![0; len],
        momentum: vec![0.0; len],
        checkpoint: Vec::new(),
        modes: Vec::new(),
    }
}

/// Completes `attempt` (with its secret), reporting `samples` samples
/// with the digest of the samples [`chunk`] sends.
async fn complete(
    client: &mut WorkersClient<Channel>,
    attempt: u64,
    samples: u64,
) -> Result<tonic::Response<pb::CompleteJobReply>, tonic::Status> {
    let req = pb::CompleteJobRequest {
        attempt_id: attempt,
        attempt_secret: secret(attempt),
        samples,
        samples_sha256: digest(0, samples),
        ..Default::default()
    };
    client.complete_job(req).await
}

async fn upload(client: &mut WorkersClient<Channel>, chunks: Vec<pb::Chunk>) -> Result<pb::UploadReply, tonic::Status> {
    client.upload_chunks(tokio_stream::iter(chunks)).await.map(|r| r.into_inner())
}

/// Clients of `server`, a submitted sweep and one worker holding the lease
/// of its first job: (sweeps, workers, sweep id, lease).
async fn submit_and_lease(
    server: &Server,
    toml: &str,
) -> (SweepsClient<Channel>, WorkersClient<Channel>, u64, pb::LeaseJobReply) {
    let mut sweeps = SweepsClient::connect(server.url.clone()).await.unwrap();
    let mut workers = WorkersClient::connect(server.url.clone()).await.unwrap();
    let sweep_id = sweeps
        .submit_sweep(pb::SubmitSweepRequest { toml: toml.into(), source_name: "g".into(), force: false })
        .await
        .unwrap()
        .into_inner()
        .sweep_id;
    let w = register(&mut workers).await;
    let lease = lease_as(&mut workers, w).await.unwrap();
    (sweeps, workers, sweep_id, lease)
}

#[tokio::test]
async fn chunks_are_checked_and_idempotent() {
    let server = start().await;
    let (mut sweeps, mut workers, sweep_id, lease) = submit_and_lease(&server, SWEEP).await;
    let a = lease.attempt_id;
    assert_eq!(lease.job.as_ref().unwrap().tau, 1.0);
    // tau = 1 at interval 0.1: 10 samples.

    // A chunk for an attempt nobody holds.
    let e = upload(&mut workers, vec![chunk(a + 1000, 0, 0, 5)]).await.unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    // Malformed: columns of different lengths, NaN, empty.
    let mut bad = chunk(a, 0, 0, 5);
    bad.w_im.pop();
    assert_eq!(upload(&mut workers, vec![bad]).await.unwrap_err().code(), Code::InvalidArgument);
    let mut nan = chunk(a, 0, 0, 5);
    nan.temperature[2] = f64::NAN;
    assert_eq!(upload(&mut workers, vec![nan]).await.unwrap_err().code(), Code::InvalidArgument);
    let mut inf = chunk(a, 0, 0, 5);
    inf.w_re[0] = f64::INFINITY;
    assert_eq!(upload(&mut workers, vec![inf]).await.unwrap_err().code(), Code::InvalidArgument);
    assert_eq!(upload(&mut workers, vec![chunk(a, 0, 0, 0)]).await.unwrap_err().code(), Code::InvalidArgument);
    // Out of order: seq 1 before seq 0.
    assert_eq!(upload(&mut workers, vec![chunk(a, 1, 5, 5)]).await.unwrap_err().code(), Code::FailedPrecondition);
    // Nothing was stored by any of the above.
    let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
    assert_eq!(st.samples_received, 0);

    // The first chunk, then a replay of it with the second: the replay is
    // acknowledged but not stored twice.
    let r = upload(&mut workers, vec![chunk(a, 0, 0, 5)]).await.unwrap();
    assert_eq!((r.chunks_accepted, r.samples_accepted), (1, 5));
    // A gap in the sample index is refused.
    assert_eq!(upload(&mut workers, vec![chunk(a, 1, 6, 1)]).await.unwrap_err().code(), Code::FailedPrecondition);
    let r = upload(&mut workers, vec![chunk(a, 0, 0, 5), chunk(a, 1, 5, 5)]).await.unwrap();
    assert_eq!((r.chunks_accepted, r.samples_accepted), (1, 5));
    let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
    assert_eq!(st.samples_received, 10);

    // Completion must report every sample the job needs.
    let e = complete(&mut workers, a, 9).await.unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition);
    complete(&mut workers, a, 10).await.unwrap();
    // Chunks after completion belong to no lease.
    assert_eq!(upload(&mut workers, vec![chunk(a, 2, 10, 1)]).await.unwrap_err().code(), Code::FailedPrecondition);
    let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
    assert_eq!((st.jobs_done, st.jobs_queued, st.samples_received), (1, 1, 10));

    // Unknown sweeps and tables.
    let e = sweeps.get_sweep(pb::GetSweepRequest { sweep_id: 999 }).await.unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    let e = sweeps.pull_table(pb::PullTableRequest { sweep_id, table: "bogus".into() }).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    // A bad sweep is INVALID_ARGUMENT and creates nothing.
    let e = sweeps
        .submit_sweep(pb::SubmitSweepRequest { toml: "name = 1".into(), source_name: "x.toml".into(), force: false })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert_eq!(sweeps.list_sweeps(pb::ListSweepsRequest {}).await.unwrap().into_inner().sweeps.len(), 1);

    let _ = server.stop.send(true);
    server.handle.await.unwrap();
}

#[tokio::test]
async fn health_service_reports_serving() {
    let server = start().await;
    let channel = Channel::from_shared(server.url.clone()).unwrap().connect().await.unwrap();
    let mut health = tonic_health::pb::health_client::HealthClient::new(channel);
    for service in ["", "granflux.v1.Sweeps", "granflux.v1.Workers"] {
        let r =
            health.check(tonic_health::pb::HealthCheckRequest { service: service.into() }).await.unwrap().into_inner();
        assert_eq!(r.status, tonic_health::pb::health_check_response::ServingStatus::Serving as i32, "{service:?}");
    }
    let _ = server.stop.send(true);
    server.handle.await.unwrap();
}

/// A worker killed while the coordinator writes its chunk (the client resets
/// the stream mid-call): the chunk is still stored and recorded in full, so
/// the job completes with every sample and nothing is left in `chunks/`.
/// Before the call bodies ran as tasks of their own, hyper dropped the
/// handler at the reset: the file was written but never recorded, and the
/// completion assembled a run without it.
///
/// The reset is sent as soon as the chunk's directory appears, while its
/// 32768 rows (2 MiB) are still being written, which takes milliseconds; if
/// the write wins the race the test still checks the ordinary path.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_chunk_whose_client_vanishes_mid_write_is_stored_whole() {
    let server = start().await;
    let data = server._dir.path().to_path_buf();
    const ROWS: usize = 32_768;
    let toml =
        "name = \"v\"\ntau = 3276.8\nseeds = 1\nrelax = 0.0\n[[scan]]\nengine = \"md\"\nalpha = [0.9]\nn = [100]\n";
    let (mut sweeps, mut workers, sweep_id, lease) = submit_and_lease(&server, toml).await;
    let a = lease.attempt_id;

    // The stream stays open after the chunk, like a worker's.
    let mut victim = workers.clone();
    let stream =
        tokio_stream::StreamExt::chain(tokio_stream::iter(vec![chunk(a, 0, 0, ROWS)]), tokio_stream::pending());
    let call = tokio::spawn(async move { victim.upload_chunks(stream).await });
    let dir = data.join(format!("chunks/a{a}"));
    let start = std::time::Instant::now();
    while !dir.exists() {
        assert!(start.elapsed() < Duration::from_secs(30), "the chunk was never written");
        tokio::time::sleep(Duration::from_micros(200)).await;
    }
    call.abort();
    let _ = call.await;

    // The chunk is counted once its row is recorded.
    let start = std::time::Instant::now();
    loop {
        let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
        if st.samples_received == ROWS as u64 {
            break;
        }
        assert!(start.elapsed() < Duration::from_secs(30), "chunk not recorded: {} samples", st.samples_received);
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    complete(&mut workers, a, ROWS as u64).await.unwrap();
    let runs: Vec<_> = std::fs::read_dir(data.join(format!("runs/sweep-{sweep_id}"))).unwrap().flatten().collect();
    assert_eq!(runs.len(), 1);
    let ts = granflux_format::read_timeseries(&runs[0].path()).unwrap();
    assert_eq!(ts.tau.len(), ROWS, "the run holds the whole chunk");
    let left: Vec<_> = std::fs::read_dir(data.join("chunks")).unwrap().flatten().map(|e| e.path()).collect();
    assert!(left.is_empty(), "left behind: {left:?}");

    let _ = server.stop.send(true);
    server.handle.await.unwrap();
}

/// Attempts are capabilities: a caller that has the token but not the
/// attempt's secret (guessing sequential attempt ids) can neither upload,
/// complete, fail nor keep alive someone else's attempt; the holder then
/// finishes the job as if nothing happened.
#[tokio::test]
async fn a_caller_without_the_attempt_secret_changes_nothing() {
    let server = start().await;
    let (mut sweeps, mut workers, sweep_id, lease) = submit_and_lease(&server, SWEEP).await;
    let a = lease.attempt_id;
    assert_eq!(lease.attempt_secret.len(), 16, "a 128-bit secret");
    let forged = |mut c: pb::Chunk| {
        c.attempt_secret = vec![0; 16];
        c
    };
    let e = upload(&mut workers, vec![forged(chunk(a, 0, 0, 10))]).await.unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    assert!(e.message().contains("does not hold the attempt"), "{e:?}");
    let mut missing = chunk(a, 0, 0, 10);
    missing.attempt_secret.clear();
    assert_eq!(upload(&mut workers, vec![missing]).await.unwrap_err().code(), Code::FailedPrecondition);
    let e = workers
        .fail_job(pb::FailJobRequest {
            attempt_id: a,
            message: "forged".into(),
            retryable: false,
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition);
    let e = workers
        .complete_job(pb::CompleteJobRequest { attempt_id: a, samples: 10, ..Default::default() })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition);
    // A heartbeat for the attempt without its secret is told to abandon it.
    let hb = workers
        .heartbeat(pb::HeartbeatRequest {
            worker_id: 1,
            attempt_ids: vec![a],
            attempt_secrets: vec![vec![1; 16]],
            worker_secret: credential(1),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(hb.abandon_attempt_ids, vec![a]);
    // Nothing changed: no sample stored, the job still running, nothing failed.
    let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
    assert_eq!((st.samples_received, st.jobs_running, st.jobs_failed), (0, 1, 0));
    // The holder uploads and completes.
    let r = upload(&mut workers, vec![chunk(a, 0, 0, 10)]).await.unwrap();
    assert_eq!(r.samples_accepted, 10);
    complete(&mut workers, a, 10).await.unwrap();
    let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
    assert_eq!(st.jobs_done, 1);
}

/// A registration beyond the bounds (0 or more than 1024 slots, a hostname
/// of 10 MB or with control characters) is refused and registers nothing.
#[tokio::test]
async fn registrations_beyond_the_bounds_are_refused() {
    let server = start().await;
    let mut workers = WorkersClient::connect(server.url.clone()).await.unwrap();
    let register = |hostname: String, slots: u32| pb::RegisterWorkerRequest { hostname, slots, version: "t".into() };
    for (req, needle) in [
        (register("h".into(), 0), "slots = 0"),
        (register("h".into(), 4_000_000_000), "slots = 4000000000: must be 1 to 1024"),
        (register("x".repeat(10 << 20), 1), "hostname: 10485760 bytes"),
        (register("evil\u{1b}[2J".into(), 1), "without control characters"),
    ] {
        let e = workers.register_worker(req).await.unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
        assert!(e.message().contains(needle), "{e:?}");
    }
    let ok = workers.register_worker(register("node-1".into(), 1024)).await.unwrap().into_inner();
    assert_eq!(ok.worker_id, 1, "the refused registrations took no worker id");
}

/// A real full disk (a 2 MiB tmpfs filled to the last byte; skipped with
/// a message where a tmpfs cannot be mounted, unless
/// GRANFLUX_REQUIRE_TMPFS=1): a chunk and a lease the coordinator cannot
/// record get UNAVAILABLE saying storage, leasing pauses (GetCluster says
/// why), the refused lease and the attempt that expires meanwhile do not
/// count (with `max_attempts = 1` either would fail its job for good), and
/// freeing the space resumes leasing without a restart: both jobs complete.
#[tokio::test]
async fn a_full_disk_pauses_leasing_fails_nothing_and_resumes_when_space_is_freed() {
    let dir = tempfile::tempdir().unwrap();
    let Some(disk) = granflux_testkit::disk::SmallDisk::mount_or_skip(&dir.path().join("mnt"), 2 << 20) else {
        return;
    };
    let data = disk.path().join("data");
    let cfg = CoordinatorConfig {
        sched: granflux_coordinator::SchedConfig { lease_timeout_ms: 1000, max_attempts: 1, max_expiries: 1 },
        ..Default::default()
    };
    let server = start_with(cfg, tempfile::tempdir().unwrap(), data).await;
    let (mut sweeps, mut workers, sweep_id, lease) = submit_and_lease(&server, SWEEP).await;
    let a = lease.attempt_id;
    let filler = disk.fill();
    assert_eq!(disk.free_bytes(), Some(0));

    // The chunk cannot be written: UNAVAILABLE, storage, and leasing pauses.
    let e = upload(&mut workers, vec![chunk(a, 0, 0, 10)]).await.unwrap_err();
    assert_eq!(e.code(), Code::Unavailable, "{e:?}");
    assert!(e.message().starts_with("storage: ") && e.message().contains("os error 28"), "{}", e.message());
    let e = lease_as(&mut workers, 1).await.unwrap_err();
    assert_eq!(e.code(), Code::Unavailable, "{e:?}");
    assert!(e.message().starts_with("storage: leasing paused"), "{}", e.message());
    let cluster = sweeps.get_cluster(pb::GetClusterRequest {}).await.unwrap().into_inner();
    assert!(cluster.leasing_paused.contains("cannot be written"), "{cluster:?}");

    // Past the lease timeout: attempt a has expired without counting.
    tokio::time::sleep(Duration::from_millis(2500)).await;
    let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
    assert_eq!((st.jobs_queued, st.jobs_running, st.jobs_failed), (2, 0, 0), "{st:?}");
    let e = lease_as(&mut workers, 1).await.unwrap_err();
    assert_eq!(e.code(), Code::Unavailable, "still full: {e:?}");

    // Space freed: leasing resumes by itself within a probe interval or two.
    std::fs::remove_file(&filler).unwrap();
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let lease = loop {
        match lease_as(&mut workers, 1).await {
            Ok(r) => break r,
            Err(e) => {
                assert_eq!(e.code(), Code::Unavailable, "{e:?}");
                assert!(std::time::Instant::now() < deadline, "leasing did not resume: {e:?}");
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
        }
    };
    let cluster = sweeps.get_cluster(pb::GetClusterRequest {}).await.unwrap().into_inner();
    assert_eq!(cluster.leasing_paused, "");
    for lease in [Some(lease), None] {
        let lease = match lease {
            Some(l) => l,
            None => lease_as(&mut workers, 1).await.unwrap(),
        };
        let b = lease.attempt_id;
        SECRETS.with(|s| s.borrow_mut().insert(b, lease.attempt_secret.clone()));
        upload(&mut workers, vec![chunk(b, 0, 0, 10)]).await.unwrap();
        complete(&mut workers, b, 10).await.unwrap();
    }
    let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
    assert_eq!((st.jobs_done, st.jobs_failed), (2, 0), "{st:?}");
    let _ = server.stop.send(true);
    server.handle.await.unwrap();
    drop(disk);
}

/// An attempt that stored chunks and then expired, or failed, is followed
/// by one that starts from zero: `samples_received` counts each sample once
/// (it counted the dead attempt's chunks and the new attempt's again: 15
/// of a 10-sample job, and 5 for a job whose only attempt had failed).
#[tokio::test]
async fn samples_are_counted_once_when_an_attempt_restarts_from_zero() {
    let cfg = CoordinatorConfig {
        sched: granflux_coordinator::SchedConfig { lease_timeout_ms: 1000, max_attempts: 5, ..Default::default() },
        ..Default::default()
    };
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().to_path_buf();
    let server = start_with(cfg, dir, data).await;
    let (mut sweeps, mut workers, sweep_id, lease) = submit_and_lease(&server, SWEEP).await;
    let received = |st: pb::SweepStatus| st.samples_received;
    let a = lease.attempt_id;
    upload(&mut workers, vec![chunk(a, 0, 0, 5)]).await.unwrap();
    let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
    assert_eq!(received(st), 5);
    // The lease expires (no heartbeat): its 5 samples will come again.
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    loop {
        let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
        if st.jobs_running == 0 {
            assert_eq!(received(st), 0, "the expired attempt's samples are taken back");
            break;
        }
        assert!(std::time::Instant::now() < deadline, "the lease did not expire: {st:?}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    // The next attempt of the job starts from zero and fails after 5 samples.
    let lease = lease_as(&mut workers, 1).await.unwrap();
    let b = lease.attempt_id;
    SECRETS.with(|s| s.borrow_mut().insert(b, lease.attempt_secret.clone()));
    upload(&mut workers, vec![chunk(b, 0, 0, 5)]).await.unwrap();
    let req = pb::FailJobRequest {
        attempt_id: b,
        attempt_secret: secret(b),
        message: "test failure".into(),
        retryable: true,
        hand_back: false,
        ..Default::default()
    };
    workers.fail_job(req).await.unwrap();
    let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
    assert_eq!(received(st), 0, "the failed attempt's samples are taken back");
    // A third attempt runs the job whole: 10 samples, counted once.
    let lease = lease_as(&mut workers, 1).await.unwrap();
    let c = lease.attempt_id;
    SECRETS.with(|s| s.borrow_mut().insert(c, lease.attempt_secret.clone()));
    upload(&mut workers, vec![chunk(c, 0, 0, 5), chunk(c, 1, 5, 5)]).await.unwrap();
    complete(&mut workers, c, 10).await.unwrap();
    let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
    assert_eq!((st.jobs_done, st.samples_received), (1, 10), "{st:?}");
    let _ = server.stop.send(true);
    server.handle.await.unwrap();
}

/// The attack of a token holder who races the lease: while a real worker
/// leases, uploads and completes 12 jobs, a hostile client spams FailJob
/// (not retryable), chunks, completions and heartbeats for the attempt ids
/// about to be handed out (they are sequential), with no secret, a zero
/// secret and a random one. Every one of its calls is refused with
/// FAILED_PRECONDITION and nothing changes: all 12 jobs are done, none
/// failed, each sample is counted once, and every run file holds the real
/// worker's samples.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_racing_the_lease_with_failures_and_chunks_changes_nothing() {
    let server = start().await;
    let toml =
        "name = \"race\"\ntau = 1.0\nseeds = 12\nrelax = 0.0\n[[scan]]\nengine = \"md\"\nalpha = [0.9]\nn = [100]\n";
    let mut sweeps = SweepsClient::connect(server.url.clone()).await.unwrap();
    let mut workers = WorkersClient::connect(server.url.clone()).await.unwrap();
    let sweep_id = sweeps
        .submit_sweep(pb::SubmitSweepRequest { toml: toml.into(), source_name: "race".into(), force: false })
        .await
        .unwrap()
        .into_inner()
        .sweep_id;
    let w = register(&mut workers).await;
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let hostile = {
        let (url, stop) = (server.url.clone(), stop.clone());
        tokio::spawn(async move {
            let mut c = WorkersClient::connect(url).await.unwrap();
            let (mut calls, mut accepted, mut other_codes) = (0u64, 0u64, Vec::new());
            let mut round = 0u64;
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                round += 1;
                let secrets = [Vec::new(), vec![0u8; 16], (0..16).map(|k| (round * 31 + k) as u8).collect()];
                for attempt in 1..=14u64 {
                    let secret = secrets[(attempt % 3) as usize].clone();
                    let fail = c.fail_job(pb::FailJobRequest {
                        attempt_id: attempt,
                        attempt_secret: secret.clone(),
                        message: "hostile".into(),
                        retryable: false,
                        ..Default::default()
                    });
                    let mut ch = chunk(attempt, 0, 0, 10);
                    ch.attempt_secret = secret.clone();
                    ch.w_re = vec![666.0; 10];
                    let results = [
                        fail.await.map(|_| ()),
                        c.upload_chunks(tokio_stream::iter(vec![ch])).await.map(|_| ()),
                        c.complete_job(pb::CompleteJobRequest {
                            attempt_id: attempt,
                            attempt_secret: secret.clone(),
                            samples: 10,
                            samples_sha256: vec![0; 32],
                            ..Default::default()
                        })
                        .await
                        .map(|_| ()),
                    ];
                    for r in results {
                        calls += 1;
                        match r {
                            Ok(()) => accepted += 1,
                            Err(e) if e.code() == Code::FailedPrecondition => {}
                            Err(e) => other_codes.push(e.code()),
                        }
                    }
                }
            }
            (calls, accepted, other_codes)
        })
    };
    let mut done = 0;
    while done < 12 {
        let l = lease_as(&mut workers, w).await.unwrap();
        let a = l.attempt_id;
        let Some(_) = l.job else { panic!("a job must be leasable: {l:?}") };
        upload(&mut workers, vec![chunk(a, 0, 0, 4), chunk(a, 1, 4, 6)]).await.unwrap();
        complete(&mut workers, a, 10).await.unwrap();
        done += 1;
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let (calls, accepted, other_codes) = hostile.await.unwrap();
    assert!(calls > 100, "the hostile client made {calls} calls");
    assert_eq!(accepted, 0, "a hostile call was accepted");
    assert!(other_codes.is_empty(), "refused with other codes: {other_codes:?}");
    let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
    assert_eq!((st.jobs_done, st.jobs_failed, st.samples_received), (12, 0, 120), "{st:?}");
    let dir = server._dir.path().join(format!("runs/sweep-{sweep_id}"));
    for run in std::fs::read_dir(dir).unwrap().flatten() {
        let ts = granflux_format::read_timeseries(&run.path()).unwrap();
        let want: Vec<f64> = (0..10).map(sample_value).collect();
        assert_eq!(ts.w_re, want, "{}", run.path().display());
    }
    let _ = server.stop.send(true);
    server.handle.await.unwrap();
}

/// Worker ids are credentials too: a heartbeat, a lease, a hand-back or a
/// goodbye naming a worker id never registered, or a registered one without
/// its credential, is refused with FAILED_PRECONDITION and changes nothing
/// (500 phantom heartbeats add no slot; nobody else can unregister a
/// worker or hand back its attempt).
#[tokio::test]
async fn phantom_and_foreign_worker_ids_are_refused() {
    let server = start().await;
    let (mut sweeps, mut workers, sweep_id, l) = submit_and_lease(&server, SWEEP).await;
    let a = l.attempt_id;
    let cluster = |c: pb::ClusterStatus| (c.workers_live, c.slots_live, c.slots_free, c.jobs_running);
    let before = cluster(sweeps.get_cluster(pb::GetClusterRequest {}).await.unwrap().into_inner());
    assert_eq!(before, (1, 1, 0, 1));
    for id in 0..500u64 {
        let phantom = 1000 + id;
        let e = workers.heartbeat(pb::HeartbeatRequest { worker_id: phantom, ..Default::default() }).await.unwrap_err();
        assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    }
    let wrong = vec![9u8; 16];
    let e = workers.lease_job(pb::LeaseJobRequest { worker_id: 77, worker_secret: wrong.clone() }).await.unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    assert!(e.message().contains("worker 77") && e.message().contains("register again"), "{e:?}");
    // Worker 1 exists, but these callers do not show its credential.
    for cred in [Vec::new(), wrong.clone(), credential(1)[..15].to_vec()] {
        let e = workers.lease_job(pb::LeaseJobRequest { worker_id: 1, worker_secret: cred.clone() }).await.unwrap_err();
        assert_eq!(e.code(), Code::FailedPrecondition);
        let e = workers
            .unregister_worker(pb::UnregisterWorkerRequest { worker_id: 1, worker_secret: cred.clone() })
            .await
            .unwrap_err();
        assert_eq!(e.code(), Code::FailedPrecondition);
        let e = workers
            .heartbeat(pb::HeartbeatRequest {
                worker_id: 1,
                attempt_ids: vec![a],
                attempt_secrets: vec![secret(a)],
                worker_secret: cred.clone(),
            })
            .await
            .unwrap_err();
        assert_eq!(e.code(), Code::FailedPrecondition);
        // A hand-back with the attempt's secret but not the worker's
        // credential.
        let e = workers
            .fail_job(pb::FailJobRequest {
                attempt_id: a,
                attempt_secret: secret(a),
                hand_back: true,
                retryable: true,
                worker_id: 1,
                worker_secret: cred,
                message: "x".into(),
            })
            .await
            .unwrap_err();
        assert_eq!(e.code(), Code::FailedPrecondition);
    }
    // Another registered worker cannot hand back worker 1's attempt even
    // with the attempt's secret.
    let other = register(&mut workers).await;
    let e = workers
        .fail_job(pb::FailJobRequest {
            attempt_id: a,
            attempt_secret: secret(a),
            hand_back: true,
            retryable: true,
            worker_id: other,
            worker_secret: credential(other),
            message: "x".into(),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition);
    assert!(e.message().contains("not held by worker"), "{e:?}");
    workers
        .unregister_worker(pb::UnregisterWorkerRequest { worker_id: other, worker_secret: credential(other) })
        .await
        .unwrap();
    // Nothing changed: one worker, one slot, the attempt still running.
    let after = cluster(sweeps.get_cluster(pb::GetClusterRequest {}).await.unwrap().into_inner());
    assert_eq!(after, before);
    let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
    assert_eq!((st.jobs_running, st.jobs_queued, st.jobs_failed), (1, 1, 0));
    // The real worker, with its credential, keeps its lease alive.
    let hb = workers
        .heartbeat(pb::HeartbeatRequest {
            worker_id: 1,
            attempt_ids: vec![a],
            attempt_secrets: vec![secret(a)],
            worker_secret: credential(1),
        })
        .await
        .unwrap()
        .into_inner();
    assert!(hb.abandon_attempt_ids.is_empty());
    let _ = server.stop.send(true);
    server.handle.await.unwrap();
}

/// A chunk that runs past the job's samples (11 for a 10-sample job, or a
/// second chunk that does) is refused as INVALID_ARGUMENT naming the bound,
/// and nothing of it is stored or counted.
#[tokio::test]
async fn a_chunk_past_the_jobs_samples_is_refused() {
    let server = start().await;
    let (mut sweeps, mut workers, sweep_id, l) = submit_and_lease(&server, SWEEP).await;
    let a = l.attempt_id;
    let e = upload(&mut workers, vec![chunk(a, 0, 0, 1753)]).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    assert!(e.message().contains("past the job's 10 samples"), "{e:?}");
    upload(&mut workers, vec![chunk(a, 0, 0, 6)]).await.unwrap();
    let e = upload(&mut workers, vec![chunk(a, 1, 6, 5)]).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
    assert_eq!(st.samples_received, 6);
    assert!(!server._dir.path().join(format!("chunks/a{a}/00000001.parquet")).exists());
    upload(&mut workers, vec![chunk(a, 1, 6, 4)]).await.unwrap();
    complete(&mut workers, a, 10).await.unwrap();
    let _ = server.stop.send(true);
    server.handle.await.unwrap();
}

/// A chunk whose row the database refuses (a trigger installed beside the
/// running coordinator makes the insert of chunk 1 fail): the chunk call
/// fails, nothing of the chunk is counted or left on disk, and a completion
/// claiming the job's samples is refused because the store holds only
/// chunk 0's. Once the database takes rows again, the same chunk is
/// accepted and the job completes with every sample.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_failed_chunk_insert_fails_the_call_and_counts_nothing() {
    let server = start().await;
    let (mut sweeps, mut workers, sweep_id, l) = submit_and_lease(&server, SWEEP).await;
    let a = l.attempt_id;
    let db = server._dir.path().join(granflux_coordinator::DB_FILE);
    let opts = sqlx::sqlite::SqliteConnectOptions::new().filename(&db).busy_timeout(Duration::from_secs(10));
    let pool = sqlx::sqlite::SqlitePoolOptions::new().max_connections(1).connect_with(opts).await.unwrap();
    sqlx::query(
        "CREATE TRIGGER test_refuse_chunk BEFORE INSERT ON chunks WHEN NEW.seq = 1 \
         BEGIN SELECT RAISE(ABORT, 'test: chunk insert refused'); END",
    )
    .execute(&pool)
    .await
    .unwrap();
    upload(&mut workers, vec![chunk(a, 0, 0, 5)]).await.unwrap();
    let e = upload(&mut workers, vec![chunk(a, 1, 5, 5)]).await.unwrap_err();
    assert!(e.message().contains("chunk insert refused"), "{e:?}");
    let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
    assert_eq!(st.samples_received, 5, "the refused chunk is not counted");
    assert!(!server._dir.path().join(format!("chunks/a{a}/00000001.parquet")).exists(), "its file is removed");
    // The scheduler's count is not what decides: the store holds 5 samples.
    let e = complete(&mut workers, a, 10).await.unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    assert!(e.message().contains("5 samples are stored"), "{e:?}");
    let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
    assert_eq!((st.jobs_done, st.jobs_running), (0, 1));
    sqlx::query("DROP TRIGGER test_refuse_chunk").execute(&pool).await.unwrap();
    let r = upload(&mut workers, vec![chunk(a, 1, 5, 5)]).await.unwrap();
    assert_eq!(r.samples_accepted, 5);
    complete(&mut workers, a, 10).await.unwrap();
    let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
    assert_eq!((st.jobs_done, st.samples_received), (1, 10));
    pool.close().await;
    let _ = server.stop.send(true);
    server.handle.await.unwrap();
}

/// The completion's digest must be that of the stored samples: one sample
/// altered (in what the worker says it computed, or a missing digest) and
/// the job is not done and no run file is kept; the right digest completes.
#[tokio::test]
async fn a_completion_whose_digest_differs_from_the_stored_samples_is_refused() {
    let server = start().await;
    let (mut sweeps, mut workers, sweep_id, l) = submit_and_lease(&server, SWEEP).await;
    let a = l.attempt_id;
    upload(&mut workers, vec![chunk(a, 0, 0, 10)]).await.unwrap();
    let mut altered = chunk(a, 0, 0, 10);
    altered.w_im[7] = f64::from_bits(altered.w_im[7].to_bits() ^ 1);
    let samples = granflux_proto::wire::samples_from_chunk(&altered, 0).unwrap();
    let wrong = granflux_proto::wire::SampleDigest::of(&samples).to_vec();
    for (digest, code) in [(wrong, Code::FailedPrecondition), (Vec::new(), Code::InvalidArgument)] {
        let req = pb::CompleteJobRequest {
            attempt_id: a,
            attempt_secret: secret(a),
            samples: 10,
            samples_sha256: digest,
            ..Default::default()
        };
        let e = workers.complete_job(req).await.unwrap_err();
        assert_eq!(e.code(), code, "{e:?}");
    }
    let runs = server._dir.path().join(format!("runs/sweep-{sweep_id}"));
    let left = std::fs::read_dir(&runs).map(|d| d.count()).unwrap_or(0);
    assert_eq!(left, 0, "no run file is kept");
    let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
    assert_eq!((st.jobs_done, st.jobs_running), (0, 1));
    complete(&mut workers, a, 10).await.unwrap();
    let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
    assert_eq!(st.jobs_done, 1);
    let _ = server.stop.send(true);
    server.handle.await.unwrap();
}

/// Bytes sent as a gRPC message as they are (to send what no encoder would).
#[derive(Clone, Default)]
struct RawCodec;

struct RawEncoder;
struct RawDecoder;

impl tonic::codec::Encoder for RawEncoder {
    type Item = Vec<u8>;
    type Error = tonic::Status;
    fn encode(&mut self, item: Vec<u8>, dst: &mut tonic::codec::EncodeBuf<'_>) -> Result<(), tonic::Status> {
        bytes::BufMut::put_slice(dst, &item);
        Ok(())
    }
}

impl tonic::codec::Decoder for RawDecoder {
    type Item = Vec<u8>;
    type Error = tonic::Status;
    fn decode(&mut self, src: &mut tonic::codec::DecodeBuf<'_>) -> Result<Option<Vec<u8>>, tonic::Status> {
        let n = bytes::Buf::remaining(src);
        Ok(Some(bytes::Buf::copy_to_bytes(src, n).to_vec()))
    }
}

impl tonic::codec::Codec for RawCodec {
    type Encode = Vec<u8>;
    type Decode = Vec<u8>;
    type Encoder = RawEncoder;
    type Decoder = RawDecoder;
    fn encoder(&mut self) -> RawEncoder {
        RawEncoder
    }
    fn decoder(&mut self) -> RawDecoder {
        RawDecoder
    }
}

/// A message that is not protobuf (a truncated varint, a wrong wire type,
/// random bytes) is the caller's fault: INVALID_ARGUMENT naming the
/// message type expected, never INTERNAL; nothing is registered or stored.
#[tokio::test]
async fn undecodable_messages_are_invalid_argument() {
    let server = start().await;
    let channel = Channel::from_shared(server.url.clone()).unwrap().connect().await.unwrap();
    let mut grpc = tonic::client::Grpc::new(channel);
    for (path, body) in [
        ("/granflux.v1.Workers/RegisterWorker", vec![0x10, 0xff]),
        ("/granflux.v1.Workers/RegisterWorker", vec![0x0b, 0x01, 0x02]),
        ("/granflux.v1.Sweeps/SubmitSweep", vec![0x0a, 0x7f, b'x']),
        ("/granflux.v1.Workers/LeaseJob", (0..64u8).map(|k| k.wrapping_mul(97).wrapping_add(13)).collect()),
    ] {
        grpc.ready().await.unwrap();
        let e = grpc
            .unary(tonic::Request::new(body.clone()), path.parse().unwrap(), RawCodec)
            .await
            .expect_err("undecodable input accepted");
        assert_eq!(e.code(), Code::InvalidArgument, "{path} {body:?}: {e:?}");
        assert!(e.message().contains("undecodable protobuf message (expected a"), "{e:?}");
    }
    let mut workers = WorkersClient::connect(server.url.clone()).await.unwrap();
    assert_eq!(register(&mut workers).await, 1, "nothing was registered before");
    let mut sweeps = SweepsClient::connect(server.url.clone()).await.unwrap();
    assert!(sweeps.list_sweeps(pb::ListSweepsRequest {}).await.unwrap().into_inner().sweeps.is_empty());
    let _ = server.stop.send(true);
    server.handle.await.unwrap();
}
