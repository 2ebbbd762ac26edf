//! Ingest benchmark (issue 5): an in-process coordinator on 127.0.0.1:0 and
//! K synthetic workers that lease MD jobs and stream valid chunks of
//! synthetic samples as fast as they can, then complete. Reports the sample
//! bytes stored per second (8 columns x 8 bytes per sample), from the first
//! lease to the last completion (chunk files, SQLite rows, and the
//! assembly of each job's run file included).
//!
//! `cargo run --release -p granflux-coordinator --example ingest -- [WORKERS] [SAMPLES_PER_JOB] [CHUNK]`

use std::time::Instant;

use granflux_coordinator::CoordinatorConfig;
use granflux_proto::v1 as pb;
use granflux_proto::v1::sweeps_client::SweepsClient;
use granflux_proto::v1::workers_client::WorkersClient;

#[tokio::main(flavor = "multi_thread")]
async fn main() {
    let args: Vec<String> = std::env::args().collect();
    let workers: usize = args.get(1).map_or(16, |s| s.parse().unwrap());
    let samples_per_job: u64 = args.get(2).map_or(100_000, |s| s.parse().unwrap());
    let chunk: u64 = args.get(3).map_or(4096, |s| s.parse().unwrap());
    let dir = tempfile::tempdir().unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    let (stop_tx, mut stop_rx) = tokio::sync::watch::channel(false);
    let data = dir.path().to_path_buf();
    let server = tokio::spawn(async move {
        granflux_coordinator::serve(&data, CoordinatorConfig::default(), listener, async move {
            let _ = stop_rx.changed().await;
        })
        .await
        .unwrap()
    });
    tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    let tau = samples_per_job as f64 * 0.1;
    let toml = format!(
        "name = \"ingest\"\ntau = {tau}\nseeds = {workers}\nrelax = 0.0\n[[scan]]\nengine = \"md\"\nalpha = [0.9]\nn = [100]\n"
    );
    let mut sweeps = SweepsClient::connect(url.clone()).await.unwrap();
    let reply = sweeps
        .submit_sweep(pb::SubmitSweepRequest { toml, source_name: "ingest".into(), force: true })
        .await
        .unwrap()
        .into_inner();
    let started = Instant::now();
    let mut tasks = Vec::new();
    for w in 0..workers {
        let url = url.clone();
        tasks.push(tokio::spawn(async move {
            let mut client = WorkersClient::connect(url).await.unwrap().max_encoding_message_size(8 << 20);
            let id = client
                .register_worker(pb::RegisterWorkerRequest {
                    hostname: format!("synthetic-{w}"),
                    slots: 1,
                    version: "bench".into(),
                })
                .await
                .unwrap()
                .into_inner();
            let lease = client
                .lease_job(pb::LeaseJobRequest { worker_id: id.worker_id, worker_secret: id.worker_secret })
                .await
                .unwrap()
                .into_inner();
            let attempt = lease.attempt_id;
            let secret = lease.attempt_secret.clone();
            let n_chunks = samples_per_job.div_ceil(chunk);
            let digest = std::sync::Arc::new(std::sync::Mutex::new(granflux_proto::wire::SampleDigest::new()));
            let digest_of_sent = digest.clone();
            let stream = tokio_stream::iter((0..n_chunks).map(move |seq| {
                let first = seq * chunk;
                let len = chunk.min(samples_per_job - first) as usize;
                let x: Vec<f64> = (0..len).map(|k| ((first as usize + k) as f64 * 0.37).sin()).collect();
                let c = pb::Chunk {
                    attempt_id: attempt,
                    attempt_secret: secret.clone(),
                    seq,
                    first_sample: first,
                    tau: (0..len).map(|k| (first as usize + k) as f64 * 0.1).collect(),
                    w_re: x.clone(),
                    w_im: x.clone(),
                    wy_re: x.clone(),
                    wy_im: x.clone(),
                    temperature: vec![0.98; len],
                    collisions: (0..len as u64).map(|k| (first + k) * 125).collect(),
                    momentum: vec![1e-17; len],
                    checkpoint: Vec::new(),
                    modes: Vec::new(),
                };
                let mut d = digest_of_sent.lock().unwrap();
                granflux_proto::wire::samples_from_chunk(&c, 0).unwrap().iter().for_each(|s| d.push(s));
                c
            }));
            client.upload_chunks(stream).await.unwrap();
            let samples_sha256 = std::mem::take(&mut *digest.lock().unwrap()).finish().to_vec();
            client
                .complete_job(pb::CompleteJobRequest {
                    attempt_id: attempt,
                    attempt_secret: lease.attempt_secret.clone(),
                    samples: samples_per_job,
                    samples_sha256,
                    ..Default::default()
                })
                .await
                .unwrap();
        }));
    }
    for t in tasks {
        t.await.unwrap();
    }
    let wall = started.elapsed().as_secs_f64();
    let bytes = workers as f64 * samples_per_job as f64 * 64.0;
    let status = sweeps.get_sweep(pb::GetSweepRequest { sweep_id: reply.sweep_id }).await.unwrap().into_inner();
    assert_eq!(status.jobs_done, workers as u64);
    println!(
        "workers={workers} samples/job={samples_per_job} chunk={chunk}: {:.1} MB of samples in {wall:.2} s = {:.1} MB/s ({:.2e} samples/s)",
        bytes / 1e6,
        bytes / 1e6 / wall,
        bytes / 64.0 / wall
    );
    let _ = stop_tx.send(true);
    let _ = server.await;
}
