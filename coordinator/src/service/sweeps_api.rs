//! The `Sweeps` service: what users call.

use super::*;

#[tonic::async_trait]
impl pb::sweeps_server::Sweeps for Coordinator {
    async fn submit_sweep(
        &self,
        req: Request<pb::SubmitSweepRequest>,
    ) -> Result<Response<pb::SubmitSweepReply>, Status> {
        let this = self.clone();
        detached(async move { this.submit_sweep_body(req).await }).await
    }

    async fn get_sweep(&self, req: Request<pb::GetSweepRequest>) -> Result<Response<pb::SweepStatus>, Status> {
        Ok(Response::new(self.status(SweepId(req.into_inner().sweep_id)).await?))
    }

    async fn list_sweeps(&self, _req: Request<pb::ListSweepsRequest>) -> Result<Response<pb::ListSweepsReply>, Status> {
        Ok(Response::new(pb::ListSweepsReply { sweeps: self.list().await }))
    }

    type WatchSweepStream = BoxStream<pb::SweepStatus>;

    async fn watch_sweep(
        &self,
        req: Request<pb::WatchSweepRequest>,
    ) -> Result<Response<Self::WatchSweepStream>, Status> {
        let sweep = SweepId(req.into_inner().sweep_id);
        self.status(sweep).await?;
        let this = self.clone();
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        tokio::spawn(async move {
            loop {
                let notified = this.inner.changed.notified();
                let status = match this.status(sweep).await {
                    Ok(s) => s,
                    Err(e) => {
                        let _ = tx.send(Err(Status::from(e))).await;
                        return;
                    }
                };
                // A finished sweep is followed on while its spot checks
                // run, unless no live worker can take them.
                let checking = status.checks_pending > 0 && status.checks_waiting.is_empty();
                let terminal = status.state() != pb::SweepState::Running && !checking;
                if tx.send(Ok(status)).await.is_err() || terminal {
                    return;
                }
                let _ = tokio::time::timeout(Duration::from_millis(500), notified).await;
            }
        });
        Ok(Response::new(Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx))))
    }

    async fn cancel_sweep(&self, req: Request<pb::CancelSweepRequest>) -> Result<Response<pb::SweepStatus>, Status> {
        let this = self.clone();
        detached(async move { this.cancel_sweep_body(req).await }).await
    }

    async fn retry_sweep(&self, req: Request<pb::RetrySweepRequest>) -> Result<Response<pb::SweepStatus>, Status> {
        let r = req.into_inner();
        let job = (r.job_id != 0).then_some(JobId(r.job_id));
        let this = self.clone();
        detached(async move { Ok(Response::new(this.retry(SweepId(r.sweep_id), job).await?)) }).await
    }

    type PullTableStream = BoxStream<pb::TablePiece>;

    async fn pull_table(&self, req: Request<pb::PullTableRequest>) -> Result<Response<Self::PullTableStream>, Status> {
        let r = req.into_inner();
        let sweep = SweepId(r.sweep_id);
        self.status(sweep).await?;
        let ctx = crate::tables::TableContext { git_revision: self.inner.cfg.git_revision.clone() };
        let bytes = crate::tables::build_table_with(&self.inner.store, sweep, &r.table, &ctx).await?;
        let pieces: Vec<Result<pb::TablePiece, Status>> =
            bytes.chunks(1 << 20).map(|c| Ok(pb::TablePiece { data: c.to_vec() })).collect();
        Ok(Response::new(Box::pin(tokio_stream::iter(pieces))))
    }

    async fn get_cluster(&self, _req: Request<pb::GetClusterRequest>) -> Result<Response<pb::ClusterStatus>, Status> {
        let (c, live) = {
            let mut st = self.inner.state.lock().await;
            (st.sched.cluster(self.now_ms()), st.sched.live_workers(self.now_ms()))
        };
        Ok(Response::new(pb::ClusterStatus {
            jobs_queued: c.jobs_queued,
            jobs_running: c.jobs_running,
            workers_live: c.workers_live,
            slots_live: c.slots_live,
            slots_free: c.slots_free,
            workers: live.into_iter().map(wire_live_worker).collect(),
            leasing_paused: self
                .storage_paused()
                .map(|p| {
                    let secs = self.now_ms().saturating_sub(p.since_ms) as f64 / 1000.0;
                    format!("for {secs:.0} s: the data directory cannot be written ({})", p.cause)
                })
                .unwrap_or_default(),
        }))
    }
}

impl Coordinator {
    pub(super) async fn submit_sweep_body(
        &self,
        req: Request<pb::SubmitSweepRequest>,
    ) -> Result<Response<pb::SubmitSweepReply>, Status> {
        let r = req.into_inner();
        let source = if r.source_name.is_empty() { "sweep" } else { r.source_name.as_str() };
        let (id, jobs, points, name, reused) = self.submit(&r.toml, source, r.force).await?;
        tracing::info!("sweep {id} ({name}) submitted from {source}: {points} points, {jobs} jobs ({reused} reused)");
        Ok(Response::new(pb::SubmitSweepReply { sweep_id: id.0, jobs, points, name, reused }))
    }

    pub(super) async fn cancel_sweep_body(
        &self,
        req: Request<pb::CancelSweepRequest>,
    ) -> Result<Response<pb::SweepStatus>, Status> {
        let s = self.cancel(SweepId(req.into_inner().sweep_id)).await?;
        tracing::info!("sweep {} cancelled: {} jobs cancelled, {} done", s.sweep_id, s.jobs_cancelled, s.jobs_done);
        Ok(Response::new(s))
    }
}

fn wire_live_worker(w: crate::sched::LiveWorker) -> pb::LiveWorker {
    pb::LiveWorker {
        worker_id: w.id.0,
        hostname: w.hostname,
        slots: w.slots,
        running: w.running,
        last_seen_ms_ago: w.last_seen_ms_ago,
    }
}
