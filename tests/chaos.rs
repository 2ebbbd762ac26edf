//! Bounded chaos: during a small MD sweep, kill (SIGKILL) a random worker or
//! the coordinator at random moments for a fixed number of rounds,
//! restarting each victim, then let the sweep finish and check that every
//! job's stored data equals a clean `granflux simulate` run bit for bit.
//!
//! The suite runs 4 rounds; `GRANFLUX_CHAOS_ROUNDS=N` runs more (the figures
//! in RELIABILITY.md). The schedule comes from a fixed seed, so the kill
//! order is reproducible; the moments depend on the machine's speed.

mod common;

use std::time::{Duration, Instant};

use common::{Proc, check_md_runs_reproduce, coordinator, spawn, submit, wait_for_file, wait_until};

fn worker(url: &str) -> Proc {
    spawn(&["worker", "--coordinator", url, "--slots", "1", "--chunk-samples", "128"])
}

/// SplitMix64: a tiny deterministic schedule generator.
fn next(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[test]
fn random_kills_lose_and_corrupt_nothing() {
    let rounds: usize = std::env::var("GRANFLUX_CHAOS_ROUNDS").ok().and_then(|s| s.parse().ok()).unwrap_or(4);
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let addr = dir.path().join("addr");
    let mut coord = coordinator(&data, "127.0.0.1:0", &addr);
    let url = wait_for_file(&addr, Duration::from_secs(30));
    let listen = url.trim_start_matches("http://").to_string();
    let seeds = 4 + rounds;
    let id = submit(
        dir.path(),
        &url,
        &format!(
            "name = \"chaos\"\ntau = 250.0\nseeds = {seeds}\nrelax = 20.0\nseed = 11\n[[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [500]\n"
        ),
    );
    let mut workers = [worker(&url), worker(&url)];
    let mut rng = 0x5eed_u64;
    let (mut worker_kills, mut coordinator_kills) = (0, 0);
    let started = Instant::now();
    for _ in 0..rounds {
        std::thread::sleep(Duration::from_millis(150 + next(&mut rng) % 600));
        if next(&mut rng).is_multiple_of(3) {
            coord.kill9();
            coordinator_kills += 1;
            std::thread::sleep(Duration::from_millis(next(&mut rng) % 500));
            coord = coordinator(&data, &listen, &addr);
            wait_for_file(&addr, Duration::from_secs(30));
        } else {
            let k = (next(&mut rng) % workers.len() as u64) as usize;
            workers[k].kill9();
            worker_kills += 1;
            workers[k] = worker(&url);
        }
    }
    let done = wait_until(&url, &id, "completion", Duration::from_secs(300), |s| s["state"] != "running");
    assert_eq!(done["state"], "done", "{done}");
    assert_eq!(done["jobs_done"].as_u64(), Some(seeds as u64));
    let (attempts, bytes) = check_md_runs_reproduce(dir.path(), &data, &url, &id, "250", "500");
    assert_eq!(attempts.len(), seeds, "each job stored exactly once");
    let retried = attempts.iter().filter(|a| **a > 1).count();
    eprintln!(
        "chaos: {rounds} rounds, {worker_kills} worker kills, {coordinator_kills} coordinator kills, {seeds} jobs \
         ({retried} re-run), {bytes} bytes compared bit for bit, nothing lost, {:.1} s",
        started.elapsed().as_secs_f64()
    );
}
