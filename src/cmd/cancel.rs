//! `granflux cancel`: cancels a sweep's queued and running jobs.

use granflux_proto::v1 as pb;

use crate::cmd::client::{Conn, connect, runtime, status_err};
use crate::cmd::progress::status_json;

/// Arguments of `granflux cancel`.
#[derive(Debug, clap::Args)]
pub(crate) struct CancelArgs {
    /// Sweep id.
    id: u64,
    #[command(flatten)]
    conn: Conn,
    /// The sweep's status after the cancel, as `status ID --json` prints it.
    #[arg(long)]
    json: bool,
}

pub(crate) fn cancel(args: CancelArgs) -> anyhow::Result<()> {
    runtime()?.block_on(async move {
        let mut client = connect(&args.conn).await?;
        let s =
            client.cancel_sweep(pb::CancelSweepRequest { sweep_id: args.id }).await.map_err(status_err)?.into_inner();
        if args.json {
            println!("{}", status_json(&s));
        } else {
            println!("sweep {} {}: {} jobs cancelled, {} done", s.sweep_id, s.state(), s.jobs_cancelled, s.jobs_done);
        }
        Ok(())
    })
}
