//! `granflux status`: one sweep's status, or every sweep's.

use granflux_proto::v1 as pb;

use crate::cmd::client::{Conn, connect, printable, runtime, status_err};
use crate::cmd::progress::{check_line, print_pulled_results, status_json, target_lines};
// Quiet on a closed pipe (`| head`) instead of a panic (src/out.rs).
use crate::outln as println;

/// Arguments of `granflux status`.
#[derive(Debug, clap::Args)]
pub(crate) struct StatusArgs {
    /// Sweep id (all sweeps if omitted).
    id: Option<u64>,
    #[command(flatten)]
    conn: Conn,
    /// JSON output: the sweep's object, or without an id an array of
    /// every sweep's (`[]` when there are none).
    #[arg(long)]
    json: bool,
}

pub(crate) fn status(args: StatusArgs) -> anyhow::Result<()> {
    runtime()?.block_on(async move {
        let mut client = connect(&args.conn).await?;
        let list = match args.id {
            Some(id) => {
                vec![client.get_sweep(pb::GetSweepRequest { sweep_id: id }).await.map_err(status_err)?.into_inner()]
            }
            None => client.list_sweeps(pb::ListSweepsRequest {}).await.map_err(status_err)?.into_inner().sweeps,
        };
        if args.json {
            match args.id {
                Some(_) => list.iter().for_each(|s| println!("{}", status_json(s))),
                None => println!("{}", serde_json::Value::Array(list.iter().map(status_json).collect())),
            }
            return Ok(());
        }
        if list.is_empty() {
            println!("no sweeps (submit one with `granflux submit SWEEP.toml`)");
        }
        for s in &list {
            println!(
                "{:>4} {:<24} {:<9} jobs {}/{} done, {} running, {} queued, {} failed; points analysed {}/{}",
                s.sweep_id,
                printable(&s.name),
                s.state(),
                s.jobs_done,
                s.jobs_total,
                s.jobs_running,
                s.jobs_queued,
                s.jobs_failed,
                s.points_analyzed,
                s.points_total
            );
            if let Some(line) = check_line(s) {
                println!("{line}");
            }
            if args.id.is_some() {
                for line in target_lines(s) {
                    println!("{line}");
                }
                if s.state() == pb::SweepState::Done {
                    print_pulled_results(&mut client, s.sweep_id).await?;
                }
            }
        }
        Ok(())
    })
}
