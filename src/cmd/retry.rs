//! `granflux retry`: queues a sweep's failed jobs again.

use granflux_proto::v1 as pb;

use crate::cmd::client::{Conn, connect, runtime, status_err};
use crate::usage::usage;

/// Arguments of `granflux retry`.
#[derive(Debug, clap::Args)]
pub(crate) struct RetryArgs {
    /// Sweep id.
    id: u64,
    /// Only this failed job (default: every failed job of the sweep).
    #[arg(long)]
    job: Option<u64>,
    #[command(flatten)]
    conn: Conn,
}

pub(crate) fn retry(args: RetryArgs) -> anyhow::Result<()> {
    if args.job == Some(0) {
        return Err(usage("--job 0: job ids start at 1"));
    }
    runtime()?.block_on(async move {
        let mut client = connect(&args.conn).await?;
        let request = pb::RetrySweepRequest { sweep_id: args.id, job_id: args.job.unwrap_or(0) };
        let s = client.retry_sweep(request).await.map_err(status_err)?.into_inner();
        println!(
            "sweep {} {}: {} jobs queued, {} failed, {} done",
            s.sweep_id,
            s.state(),
            s.jobs_queued,
            s.jobs_failed,
            s.jobs_done
        );
        Ok(())
    })
}
