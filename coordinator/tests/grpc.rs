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

fn chunk(attempt: u64, seq: u64, first: u64, len: usize) -> pb::Chunk {
    let x: Vec<f64> = (0..len).map(|k| (k as f64).sin()).collect();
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

/// Completes `attempt` (with its secret), reporting `samples` samples.
async fn complete(
    client: &mut WorkersClient<Channel>,
    attempt: u64,
    samples: u64,
) -> Result<tonic::Response<pb::CompleteJobReply>, tonic::Status> {
    let req =
        pb::CompleteJobRequest { attempt_id: attempt, attempt_secret: secret(attempt), samples, ..Default::default() };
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
    let w = workers
        .register_worker(pb::RegisterWorkerRequest { hostname: "t".into(), slots: 1, version: "t".into() })
        .await
        .unwrap()
        .into_inner()
        .worker_id;
    let lease = workers.lease_job(pb::LeaseJobRequest { worker_id: w }).await.unwrap().into_inner();
    SECRETS.with(|s| s.borrow_mut().insert(lease.attempt_id, lease.attempt_secret.clone()));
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
    let r = upload(&mut workers, vec![chunk(a, 0, 0, 5), chunk(a, 1, 5, 5)]).await.unwrap();
    assert_eq!((r.chunks_accepted, r.samples_accepted), (1, 5));
    // A gap in the sample index is refused.
    assert_eq!(upload(&mut workers, vec![chunk(a, 2, 11, 1)]).await.unwrap_err().code(), Code::FailedPrecondition);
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
        .heartbeat(pb::HeartbeatRequest { worker_id: 999, attempt_ids: vec![a], attempt_secrets: vec![vec![1; 16]] })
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
        sched: granflux_coordinator::SchedConfig { lease_timeout_ms: 1000, max_attempts: 1 },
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
    let e = workers.lease_job(pb::LeaseJobRequest { worker_id: 1 }).await.unwrap_err();
    assert_eq!(e.code(), Code::Unavailable, "{e:?}");
    assert!(e.message().starts_with("storage: leasing paused"), "{}", e.message());
    let cluster = sweeps.get_cluster(pb::GetClusterRequest {}).await.unwrap().into_inner();
    assert!(cluster.leasing_paused.contains("cannot be written"), "{cluster:?}");

    // Past the lease timeout: attempt a has expired without counting.
    tokio::time::sleep(Duration::from_millis(2500)).await;
    let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
    assert_eq!((st.jobs_queued, st.jobs_running, st.jobs_failed), (2, 0, 0), "{st:?}");
    let e = workers.lease_job(pb::LeaseJobRequest { worker_id: 1 }).await.unwrap_err();
    assert_eq!(e.code(), Code::Unavailable, "still full: {e:?}");

    // Space freed: leasing resumes by itself within a probe interval or two.
    std::fs::remove_file(&filler).unwrap();
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let lease = loop {
        match workers.lease_job(pb::LeaseJobRequest { worker_id: 1 }).await {
            Ok(r) => break r.into_inner(),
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
            None => workers.lease_job(pb::LeaseJobRequest { worker_id: 1 }).await.unwrap().into_inner(),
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
        sched: granflux_coordinator::SchedConfig { lease_timeout_ms: 1000, max_attempts: 5 },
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
    let lease = workers.lease_job(pb::LeaseJobRequest { worker_id: 1 }).await.unwrap().into_inner();
    let b = lease.attempt_id;
    SECRETS.with(|s| s.borrow_mut().insert(b, lease.attempt_secret.clone()));
    upload(&mut workers, vec![chunk(b, 0, 0, 5)]).await.unwrap();
    let req = pb::FailJobRequest {
        attempt_id: b,
        attempt_secret: secret(b),
        message: "test failure".into(),
        retryable: true,
        hand_back: false,
    };
    workers.fail_job(req).await.unwrap();
    let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
    assert_eq!(received(st), 0, "the failed attempt's samples are taken back");
    // A third attempt runs the job whole: 10 samples, counted once.
    let lease = workers.lease_job(pb::LeaseJobRequest { worker_id: 1 }).await.unwrap().into_inner();
    let c = lease.attempt_id;
    SECRETS.with(|s| s.borrow_mut().insert(c, lease.attempt_secret.clone()));
    upload(&mut workers, vec![chunk(c, 0, 0, 5), chunk(c, 1, 5, 5)]).await.unwrap();
    complete(&mut workers, c, 10).await.unwrap();
    let st = sweeps.get_sweep(pb::GetSweepRequest { sweep_id }).await.unwrap().into_inner();
    assert_eq!((st.jobs_done, st.samples_received), (1, 10), "{st:?}");
    let _ = server.stop.send(true);
    server.handle.await.unwrap();
}
