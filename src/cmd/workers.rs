//! `granflux workers`: the live workers of a coordinator (host, slots,
//! running jobs, last call) and the cluster's totals, from `GetCluster`.

use granflux_proto::v1 as pb;
use serde_json::json;

use crate::cmd::client::{Conn, connect, runtime, status_err};
// Quiet on a closed pipe (`| head`) instead of a panic (src/out.rs).
use crate::outln as println;

/// Arguments of `granflux workers`.
#[derive(Debug, clap::Args)]
pub(crate) struct WorkersArgs {
    #[command(flatten)]
    conn: Conn,
    /// One JSON object: the totals and a `workers` list.
    #[arg(long)]
    json: bool,
}

pub(crate) fn run(args: WorkersArgs) -> anyhow::Result<()> {
    runtime()?.block_on(async move {
        let mut client = connect(&args.conn).await?;
        let c = client.get_cluster(pb::GetClusterRequest {}).await.map_err(status_err)?.into_inner();
        if args.json {
            let workers: Vec<_> = c
                .workers
                .iter()
                .map(|w| {
                    json!({
                        "worker_id": w.worker_id,
                        "hostname": w.hostname,
                        "slots": w.slots,
                        "running": w.running,
                        "last_seen_seconds_ago": w.last_seen_ms_ago as f64 / 1000.0,
                    })
                })
                .collect();
            let v = json!({
                "workers_live": c.workers_live,
                "slots_live": c.slots_live,
                "slots_free": c.slots_free,
                "jobs_queued": c.jobs_queued,
                "jobs_running": c.jobs_running,
                "leasing_paused": c.leasing_paused,
                "workers": workers,
            });
            println!("{v}");
            return Ok(());
        }
        println!("{:>6}  {:<32} {:>5} {:>7}  last call", "worker", "host", "slots", "running");
        for w in &c.workers {
            let host = if w.hostname.is_empty() { "(registered before a restart)" } else { w.hostname.as_str() };
            println!(
                "{:>6}  {:<32} {:>5} {:>7}  {:.1} s ago",
                w.worker_id,
                host,
                w.slots,
                w.running,
                w.last_seen_ms_ago as f64 / 1000.0
            );
        }
        println!(
            "{} live workers, {} slots ({} free); {} jobs queued, {} running",
            c.workers_live, c.slots_live, c.slots_free, c.jobs_queued, c.jobs_running
        );
        if !c.leasing_paused.is_empty() {
            // The cause names paths: escaped like every text a terminal shows.
            let cause: String = c
                .leasing_paused
                .chars()
                .map(|ch| if ch.is_control() { ch.escape_unicode().to_string() } else { ch.to_string() })
                .collect();
            println!("leasing paused {cause}");
        }
        Ok(())
    })
}
