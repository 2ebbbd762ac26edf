//! `granflux watch`: follows a sweep to its end.

use granflux_proto::v1 as pb;

use crate::cmd::client::{Conn, connect, runtime};
use crate::cmd::progress::{OnLoss, finished_ok, follow, print_pulled_results};

/// Arguments of `granflux watch`.
#[derive(Debug, clap::Args)]
pub(crate) struct WatchArgs {
    /// Sweep id.
    id: u64,
    #[command(flatten)]
    conn: Conn,
    /// One JSON object per progress event.
    #[arg(long)]
    json: bool,
}

pub(crate) fn watch(args: WatchArgs) -> anyhow::Result<()> {
    runtime()?.block_on(async move {
        let mut client = connect(&args.conn).await?;
        let last = follow(&mut client, args.id, args.json, OnLoss::Reconnect).await?;
        if !args.json && last.state() == pb::SweepState::Done {
            print_pulled_results(&mut client, args.id).await?;
        }
        finished_ok(&last)
    })
}
