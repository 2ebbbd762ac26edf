//! `granflux submit`: sends a sweep file to a coordinator.

use std::path::{Path, PathBuf};

use granflux_proto::v1 as pb;
use serde_json::{Value, json};

use crate::cmd::client::{Client, Conn, connect, printable, runtime, status_err};
use crate::usage::usage;

/// Arguments of `granflux submit`.
#[derive(Debug, clap::Args)]
pub(crate) struct SubmitArgs {
    /// The sweep file (TOML).
    sweep: PathBuf,
    /// Recompute jobs identical to stored ones (same engine version,
    /// parameters and seed) instead of reusing their data.
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    conn: Conn,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

pub(crate) fn read_sweep(path: &Path) -> anyhow::Result<String> {
    let cannot = |e: std::io::Error| usage(format!("{}: cannot read the sweep file ({e})", path.display()));
    let bytes = std::fs::metadata(path).map_err(cannot)?.len();
    if bytes > granflux_coordinator::MAX_SWEEP_FILE_BYTES {
        return Err(usage(granflux_coordinator::sweep_file_too_big(&path.display().to_string(), bytes)));
    }
    std::fs::read_to_string(path).map_err(cannot)
}

pub(crate) async fn submit_text(
    client: &mut Client,
    toml: String,
    path: &Path,
    force: bool,
) -> anyhow::Result<pb::SubmitSweepReply> {
    let request = pb::SubmitSweepRequest { toml, source_name: path.display().to_string(), force };
    Ok(client.submit_sweep(request).await.map_err(status_err)?.into_inner())
}

/// The `--json` object of a submission (`run` adds the data directory).
pub(crate) fn submitted_json(reply: &pb::SubmitSweepReply) -> Value {
    json!({"sweep_id": reply.sweep_id, "jobs": reply.jobs, "points": reply.points, "name": reply.name, "reused": reply.reused})
}

pub(crate) fn submit(args: SubmitArgs) -> anyhow::Result<()> {
    let text = read_sweep(&args.sweep)?;
    runtime()?.block_on(async move {
        let mut client = connect(&args.conn).await?;
        let reply = submit_text(&mut client, text, &args.sweep, args.force).await?;
        if args.json {
            println!("{}", submitted_json(&reply));
        } else {
            println!("{}", reply.sweep_id);
            eprintln!(
                "sweep {} ({}): {} points, {} jobs ({} reused from stored identical jobs)",
                reply.sweep_id,
                printable(&reply.name),
                reply.points,
                reply.jobs,
                reply.reused
            );
        }
        Ok(())
    })
}
