//! The `Workers` service: register, lease, heartbeat, upload, complete, fail;
//! and the checkpoints that come with the chunks.

use super::*;

#[tonic::async_trait]
impl pb::workers_server::Workers for Coordinator {
    async fn register_worker(
        &self,
        req: Request<pb::RegisterWorkerRequest>,
    ) -> Result<Response<pb::RegisterWorkerReply>, Status> {
        let this = self.clone();
        detached(async move { this.register_worker_body(req).await }).await
    }

    async fn lease_job(&self, req: Request<pb::LeaseJobRequest>) -> Result<Response<pb::LeaseJobReply>, Status> {
        let (this, started) = (self.clone(), std::time::Instant::now());
        let reply = detached(async move { this.lease_job_body(req).await }).await;
        crate::metrics::request_latency("LeaseJob", started);
        reply
    }

    async fn heartbeat(&self, req: Request<pb::HeartbeatRequest>) -> Result<Response<pb::HeartbeatReply>, Status> {
        let r = req.into_inner();
        let now = self.now_ms();
        let worker = WorkerId(r.worker_id);
        let abandon = {
            let mut st = self.inner.state.lock().await;
            st.check_worker(worker, &r.worker_secret)?;
            // Only attempts shown with their secret are kept alive; the
            // others are the caller's to abandon (it does not hold them).
            let (mut held, mut foreign) = (Vec::new(), Vec::new());
            for (i, a) in r.attempt_ids.iter().enumerate() {
                let a = AttemptId(*a);
                let secret = r.attempt_secrets.get(i).map_or(&[][..], Vec::as_slice);
                if st.check_holder(a, secret).is_ok() { held.push(a) } else { foreign.push(a) }
            }
            st.sched.worker_seen(worker, now);
            let mut abandon = st.sched.heartbeat(worker, &held, now);
            abandon.extend(foreign);
            abandon
        };
        Ok(Response::new(pb::HeartbeatReply { abandon_attempt_ids: abandon.iter().map(|a| a.0).collect() }))
    }

    async fn upload_chunks(&self, req: Request<Streaming<pb::Chunk>>) -> Result<Response<pb::UploadReply>, Status> {
        let mut stream = req.into_inner();
        let (mut chunks, mut samples) = (0u64, 0u64);
        while let Some(chunk) = stream.next().await {
            let chunk = chunk?;
            let this = self.clone();
            if let Some(rows) = detached(async move { this.store_chunk(chunk).await }).await? {
                chunks += 1;
                samples += rows;
            }
        }
        Ok(Response::new(pb::UploadReply { chunks_accepted: chunks, samples_accepted: samples }))
    }

    async fn complete_job(
        &self,
        req: Request<pb::CompleteJobRequest>,
    ) -> Result<Response<pb::CompleteJobReply>, Status> {
        let (this, started) = (self.clone(), std::time::Instant::now());
        let reply = detached(async move { this.complete_job_body(req).await }).await;
        crate::metrics::request_latency("CompleteJob", started);
        reply
    }

    async fn unregister_worker(
        &self,
        req: Request<pb::UnregisterWorkerRequest>,
    ) -> Result<Response<pb::UnregisterWorkerReply>, Status> {
        let r = req.into_inner();
        let worker = WorkerId(r.worker_id);
        let mut st = self.inner.state.lock().await;
        st.check_worker(worker, &r.worker_secret)?;
        let host = st.sched.worker_gone(worker).unwrap_or_default();
        tracing::info!("worker {worker} (host {host}) left: it unregistered");
        Ok(Response::new(pb::UnregisterWorkerReply {}))
    }

    async fn fail_job(&self, req: Request<pb::FailJobRequest>) -> Result<Response<pb::FailJobReply>, Status> {
        let this = self.clone();
        detached(async move { this.fail_job_body(req).await }).await
    }
}

/// The samples a run's recorded chunks hold when they are numbered 0, 1,
/// ... and each starts where the one before ended; None when they do not.
fn chunks_cover(chunks: &[crate::store::ChunkRow]) -> Option<u64> {
    let mut rows = 0u64;
    for (k, c) in chunks.iter().enumerate() {
        if c.seq != k as u64 || c.first_sample != rows {
            return None;
        }
        rows += c.rows;
    }
    Some(rows)
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The bodies of the calls that change state, run by [`detached`].
impl Coordinator {
    /// The attempt's recorded chunks, when they hold exactly the job's
    /// `expected` samples, in order and without a hole, and the worker
    /// reports as many: what counts is what the store holds, not what the
    /// scheduler reserved.
    async fn chunks_holding(
        &self,
        attempt: AttemptId,
        expected: u64,
        reported: u64,
    ) -> Result<Vec<crate::store::ChunkRow>, Status> {
        let chunks = self.inner.store.chunks_of(attempt).await?;
        let stored = chunks_cover(&chunks);
        if stored != Some(expected) || reported != expected {
            let stored = stored.map_or_else(|| "chunks with a hole are".to_string(), |n| format!("{n} samples are"));
            return Err(Status::failed_precondition(format!(
                "attempt {attempt}: {stored} stored, the worker reports {reported}, the job needs {expected}"
            )));
        }
        Ok(chunks)
    }

    /// Stores one chunk (and its checkpoint): reserves its sequence number,
    /// writes the file, records it. Returns its rows, or None for a
    /// duplicate of a chunk already stored.
    pub(super) async fn store_chunk(&self, chunk: pb::Chunk) -> Result<Option<u64>, Status> {
        let attempt = AttemptId(chunk.attempt_id);
        let shells = {
            let st = self.inner.state.lock().await;
            let job = st.check_holder(attempt, &chunk.attempt_secret)?.job;
            // The job's shells fix how many modes each sample carries.
            st.jobs.get(&job).map_or(granflux_engine::Shells::ONE, |j| j.spec.shells)
        };
        let vectors = granflux_engine::ModeSet::new(shells).vectors().len();
        let rows = wire::samples_from_chunk(&chunk, vectors).map_err(CoordinatorError::InvalidData)?;
        let rows_n = rows.len() as u64;
        // A checkpoint must decode and resume exactly after this chunk.
        let checkpoint_ok = if chunk.checkpoint.is_empty() {
            false
        } else {
            let ckpt = granflux_engine::Checkpoint::from_bytes(&chunk.checkpoint)
                .map_err(|e| Status::invalid_argument(format!("chunk {}: checkpoint: {e}", chunk.seq)))?;
            let after = chunk.first_sample + rows.len() as u64;
            if ckpt.samples_emitted() != after {
                return Err(Status::invalid_argument(format!(
                    "chunk {}: checkpoint resumes at sample {} but the chunk ends at {after}",
                    chunk.seq,
                    ckpt.samples_emitted()
                )));
            }
            true
        };
        // Check the holder, the job's length and the sequence number and
        // reserve the number in one step, so two streams replaying the same
        // attempt cannot both store a chunk. If storing then fails, the
        // reservation is taken back (nothing of the chunk counts) and the
        // call fails; the completion is checked against the store anyway.
        let (verdict, job_of_chunk, checks) = {
            let mut st = self.inner.state.lock().await;
            let lease = st.check_holder(attempt, &chunk.attempt_secret)?;
            let (job, checks) = (lease.job, lease.checks);
            let n_samples = st.jobs[&job].spec.plan().n_samples();
            let end = chunk.first_sample.saturating_add(rows_n);
            if end > n_samples {
                return Err(Status::invalid_argument(format!(
                    "chunk {} of attempt {attempt}: samples {}..{end} run past the job's {n_samples} samples \
                     (first_sample + the chunk's length must be at most {n_samples})",
                    chunk.seq, chunk.first_sample
                )));
            }
            let v = st.sched.check_chunk(attempt, chunk.seq, chunk.first_sample);
            if v == Ok(ChunkVerdict::Accept) {
                st.sched.chunk_stored(attempt, rows_n, self.now_ms());
            }
            (v, job, checks)
        };
        match verdict {
            Err(refusal) => return Err(refused(refusal)),
            Ok(ChunkVerdict::Duplicate) => return Ok(None),
            Ok(ChunkVerdict::Accept) => {}
        }
        let seq = chunk.seq;
        let dir = self.inner.store.dir().to_path_buf();
        let rows_for_file = rows.clone();
        let written =
            tokio::task::spawn_blocking(move || data::write_chunk(&dir, attempt, seq, shells, &rows_for_file))
                .await
                .map_err(|e| CoordinatorError::Storage(format!("chunk writer: {e}")))
                .and_then(|r| r);
        let recorded = match written {
            Ok(rel) => match self.inner.store.insert_chunk(attempt, seq, chunk.first_sample, rows_n, &rel).await {
                Ok(()) => Ok(()),
                Err(e) => {
                    // Not recorded: the file is nobody's.
                    data::remove_files(self.inner.store.dir(), &[rel]);
                    Err(e)
                }
            },
            Err(e) => Err(e),
        };
        if let Err(e) = recorded {
            let taken_back = self.inner.state.lock().await.sched.chunk_not_stored(attempt, seq, rows_n);
            tracing::warn!(
                "attempt {attempt}: chunk {seq} not stored ({e}); {}",
                if taken_back {
                    "nothing of it counts and it may be sent again"
                } else {
                    "the attempt has a hole and cannot complete"
                }
            );
            return Err(self.storage_failed(e).into());
        }
        // A cancel that came while the chunk was written removed the
        // attempt's chunks before this one was recorded: remove it too.
        // Likewise a spot check dropped meanwhile (its sweep cancelled).
        let check_dropped = checks && self.inner.state.lock().await.sched.lease_of(attempt).is_none();
        if check_dropped || self.job_cancelled(job_of_chunk).await {
            let paths = self.inner.store.delete_chunks_of(attempt).await?;
            data::remove_files(self.inner.store.dir(), &paths);
            data::remove_chunks(self.inner.store.dir(), attempt);
            return Err(refused(Refusal::NoLease(attempt)));
        }
        metrics::counter!(crate::metrics::CHUNKS_INGESTED).increment(1);
        metrics::counter!(crate::metrics::SAMPLES_INGESTED).increment(rows.len() as u64);
        metrics::counter!(crate::metrics::INGESTED_BYTES)
            .increment(64 * rows.len() as u64 + chunk.checkpoint.len() as u64);
        // A spot check never resumes: its checkpoints are not kept.
        if checkpoint_ok && !checks {
            self.store_checkpoint(attempt, seq, chunk.first_sample + rows.len() as u64, chunk.checkpoint)
                .await
                .map_err(|e| self.storage_failed(e))?;
        }
        let now = self.now_ms();
        let mut st = self.inner.state.lock().await;
        let last_collisions = rows.last().map(|s| s.collisions).unwrap_or(0);
        let prev = st.attempt_collisions.insert(attempt, last_collisions).unwrap_or(0);
        // A spot check's samples are not the sweep's: they are compared, not kept.
        let job = st.sched.lease_of(attempt).filter(|l| !l.checks).map(|l| l.job);
        if let Some(sweep) = job.and_then(|j| st.jobs.get(&j)).map(|i| i.sweep)
            && let Some(s) = st.sweeps.get_mut(&sweep)
        {
            s.samples_received += rows.len() as u64;
            s.collisions_received += last_collisions.saturating_sub(prev);
            s.history.push_back((now, s.collisions_received, s.samples_received));
            while s.history.front().is_some_and(|h| now.saturating_sub(h.0) > 10_000) && s.history.len() > 2 {
                s.history.pop_front();
            }
        }
        drop(st);
        self.inner.changed.notify_waiters();
        Ok(Some(rows.len() as u64))
    }

    pub(super) async fn register_worker_body(
        &self,
        req: Request<pb::RegisterWorkerRequest>,
    ) -> Result<Response<pb::RegisterWorkerReply>, Status> {
        let r = req.into_inner();
        if r.slots == 0 || r.slots > wire::MAX_WORKER_SLOTS {
            return Err(Status::invalid_argument(format!(
                "slots = {}: must be 1 to {} (run several workers on a bigger node)",
                r.slots,
                wire::MAX_WORKER_SLOTS
            )));
        }
        for (name, value) in [("hostname", &r.hostname), ("version", &r.version)] {
            if value.len() > wire::MAX_WORKER_NAME_BYTES || value.chars().any(char::is_control) {
                return Err(Status::invalid_argument(format!(
                    "{name}: {} bytes; must be at most {} bytes without control characters",
                    value.len(),
                    wire::MAX_WORKER_NAME_BYTES
                )));
            }
        }
        let id = self
            .inner
            .store
            .insert_worker(&r.hostname, r.slots, &r.version, unix_now())
            .await
            .map_err(|e| self.storage_failed(e))?;
        tracing::info!("worker {id} registered: host {}, {} slots, version {}", r.hostname, r.slots, r.version);
        let credential = fresh_secret();
        {
            let mut st = self.inner.state.lock().await;
            st.sched.worker_registered(id, r.slots, self.now_ms(), credential);
            st.sched.worker_host(id, &r.hostname);
        }
        metrics::counter!(crate::metrics::WORKERS_REGISTERED).increment(1);
        Ok(Response::new(pb::RegisterWorkerReply {
            worker_id: id.0,
            heartbeat_interval_ms: self.inner.cfg.heartbeat_interval_for_workers().as_millis() as u64,
            lease_timeout_ms: self.inner.cfg.sched.lease_timeout_ms,
            worker_secret: credential.0.to_vec(),
        }))
    }

    pub(super) async fn lease_job_body(
        &self,
        req: Request<pb::LeaseJobRequest>,
    ) -> Result<Response<pb::LeaseJobReply>, Status> {
        let r = req.into_inner();
        let worker = WorkerId(r.worker_id);
        self.inner.state.lock().await.check_worker(worker, &r.worker_secret)?;
        loop {
            let reply = self.lease_one(worker).await?;
            // A job whose identical twin is stored done meanwhile (queued
            // before the twin finished, e.g. by a sweep interrupted and
            // submitted again) takes the twin's run instead of running.
            if let Some(r) = reply {
                return Ok(Response::new(r));
            }
        }
    }

    /// Takes a job whose identical twin (same [`crate::store::job_key`]) is
    /// already stored done, instead of running it again: the lease is
    /// completed with the twin's verified run. Returns false (nothing
    /// changed but the lease, which is then the worker's to run) when there
    /// is no usable twin, or the job's sweep recomputes (`--force`).
    async fn adopt_stored_twin(&self, job: JobId, attempt: AttemptId) -> Result<bool, CoordinatorError> {
        let (info, force) = {
            let st = self.inner.state.lock().await;
            let info = st.jobs[&job].clone();
            let force = st.sweeps.get(&info.sweep).is_some_and(|s| s.force);
            (info, force)
        };
        if force {
            return Ok(false);
        }
        let key = crate::store::job_key(&info.spec, info.spec.seed);
        let Some(twin) = self.inner.store.done_twin(&key, job).await? else { return Ok(false) };
        if let Err(e) =
            crate::store::verify_blocking(self.inner.store.dir(), &twin.run_path, twin.run_sha256.clone(), twin.run_job)
                .await
        {
            tracing::warn!("job {job}: not reusing job {}'s run: {e}", twin.job);
            return Ok(false);
        }
        // The samples before a checkpoint this job had are counted
        // already: the twin's run adds the rest.
        let already = {
            let mut st = self.inner.state.lock().await;
            let Ok((_, lease)) = st.sched.complete(attempt) else { return Ok(false) };
            lease.samples
        };
        self.inner.store.adopt_twin(job, &twin).await?;
        let (point, done) = {
            let mut st = self.inner.state.lock().await;
            if let Some(s) = st.sweeps.get_mut(&info.sweep) {
                s.samples_received += info.spec.plan().n_samples().saturating_sub(already);
            }
            (info.point, st.sched.point_done(info.point))
        };
        tracing::info!("job {job}: identical to stored job {}; its run is reused, not recomputed", twin.job);
        if done {
            self.schedule_analysis(point).await;
        }
        self.inner.changed.notify_waiters();
        Ok(true)
    }

    /// One lease: the reply, or None when the job taken was done by reusing
    /// a stored twin, or its lease was taken back while it was recorded
    /// (then lease again).
    async fn lease_one(&self, worker: WorkerId) -> Result<Option<pb::LeaseJobReply>, Status> {
        let now = self.now_ms();
        if let Some(p) = self.storage_paused() {
            self.inner.state.lock().await.sched.worker_seen(worker, now);
            return Err(Status::unavailable(crate::error::bounded_message(&format!(
                "storage: leasing paused for {:.0} s: the data directory cannot be written ({}); jobs stay queued \
                 and the coordinator resumes by itself when it can write",
                now.saturating_sub(p.since_ms) as f64 / 1000.0,
                p.cause
            ))));
        }
        // The lease and its secret come into being together, in memory and
        // before anything is written: no call for the attempt can pass
        // without the secret, which only this reply carries.
        let secret = fresh_secret();
        let leased = {
            let mut st = self.inner.state.lock().await;
            st.sched.worker_seen(worker, now);
            match st.sched.lease(worker, now, secret) {
                Some((job, attempt)) => {
                    let entry = st.sched.job(job);
                    let attempts = entry.map(|e| e.attempts_run()).unwrap_or(1);
                    let resume = entry.and_then(|e| e.resume);
                    let file = st.checkpoint_files.get(&job).cloned();
                    let checks = st.sched.lease_of(attempt).is_some_and(|l| l.checks);
                    Some((job, attempt, attempts, job_spec_pb(job, &st.jobs[&job]), resume.zip(file), checks))
                }
                None => None,
            }
        };
        let Some((job, attempt, attempts, spec, resume, checks)) = leased else {
            // A worker found odd is given nothing (and not told "drained":
            // it stays registered under its id instead of coming back as
            // a new worker).
            let st = self.inner.state.lock().await;
            let drained = st.sched.queue_empty() && !st.sched.is_distrusted(worker);
            return Ok(Some(pb::LeaseJobReply { drained, ..Default::default() }));
        };
        if checks {
            return self.lease_check(job, attempt, worker, spec, secret).await;
        }
        match self.adopt_stored_twin(job, attempt).await {
            Ok(true) => return Ok(None),
            Ok(false) => {}
            Err(e) => return Err(self.lease_not_recorded(job, attempt, e).await),
        }
        if let Err(e) = self.inner.store.start_attempt(attempt, job, worker, attempts, unix_now()).await {
            return Err(self.lease_not_recorded(job, attempt, e).await);
        }
        // A cancel (or an expiry) that took the lease while it was being
        // written has stored the job's new state already, and the row just
        // written says running: store the state in force again, so no
        // cancelled job stays `running` in the database (a restart would
        // queue it and compute it for a cancelled sweep).
        let taken = {
            let st = self.inner.state.lock().await;
            if st.sched.lease_of(attempt).is_none() {
                st.sched.job(job).map(|e| JobStatus::from(e.state))
            } else {
                None
            }
        };
        if let Some(now_state) = taken {
            let note = "the lease was taken back while it was recorded (sweep cancelled or lease expired)";
            self.inner
                .store
                .end_attempt(attempt, AttemptState::Lost, job, now_state, Some(note), unix_now())
                .await
                .map_err(|e| self.storage_failed(e))?;
            tracing::info!("job {job}: attempt {attempt}: {note}; the job is {}", now_state.as_str());
            return Ok(None);
        }
        tracing::info!("job {job}: attempt {attempt} leased to worker {worker} (try {attempts})");
        metrics::counter!(crate::metrics::LEASES).increment(1);
        let mut reply = pb::LeaseJobReply {
            job: Some(spec),
            attempt_id: attempt.0,
            attempt_secret: secret.0.to_vec(),
            ..Default::default()
        };
        if let Some((r, file)) = resume {
            // The chunks before the checkpoint become this attempt's; the
            // dead attempt's later chunks are dropped.
            let dropped = match self.inner.store.hand_over_chunks(job, r, attempt).await {
                Ok(d) => d,
                Err(e) => {
                    // The attempt's row is stored: end it as handed back.
                    let note = format!("lease not recorded ({e}); not counted as an attempt");
                    let status = self.lease_not_recorded(job, attempt, e).await;
                    let _ =
                        self.inner.store.hand_back(attempt, job, attempts.saturating_sub(1), &note, unix_now()).await;
                    return Err(status);
                }
            };
            data::remove_files(self.inner.store.dir(), &dropped);
            match std::fs::read(self.inner.store.dir().join(&file)) {
                Ok(bytes) => {
                    self.inner.state.lock().await.sched.set_resume(job, Some(Resume { attempt, ..r }));
                    tracing::info!("job {job}: attempt {attempt} resumes at sample {}", r.samples);
                    reply.checkpoint = bytes;
                    reply.resume_seq = r.next_seq;
                    reply.resume_sample = r.samples;
                }
                Err(e) => {
                    tracing::warn!("job {job}: checkpoint {file} unreadable ({e}); attempt {attempt} starts from zero");
                    self.drop_checkpoint(job).await?;
                    let mut st = self.inner.state.lock().await;
                    st.sched.restart_from_zero(attempt);
                    // The checkpointed samples will be sent again.
                    st.uncount_resent(job, r.samples);
                    drop(st);
                    let moved = self.inner.store.delete_chunks_of(attempt).await?;
                    data::remove_files(self.inner.store.dir(), &moved);
                }
            }
        }
        self.inner.changed.notify_waiters();
        Ok(Some(reply))
    }

    /// Records a spot-check lease (a done job re-run on a second worker,
    /// from zero) and hands it out; the job's row is not touched.
    async fn lease_check(
        &self,
        job: JobId,
        attempt: AttemptId,
        worker: WorkerId,
        spec: pb::JobSpec,
        secret: Secret,
    ) -> Result<Option<pb::LeaseJobReply>, Status> {
        if let Err(e) = self.inner.store.start_check_attempt(attempt, job, worker, unix_now()).await {
            {
                let mut st = self.inner.state.lock().await;
                let _ = st.sched.check_ended(attempt, false);
            }
            return Err(self.storage_failed(e).into());
        }
        // A cancel that dropped the check while it was recorded.
        if self.inner.state.lock().await.sched.lease_of(attempt).is_none() {
            self.inner
                .store
                .end_check_attempt((attempt, job), AttemptState::Lost, false, unix_now())
                .await
                .map_err(|e| self.storage_failed(e))?;
            return Ok(None);
        }
        tracing::info!("job {job}: spot check attempt {attempt} leased to worker {worker}");
        metrics::counter!(crate::metrics::LEASES).increment(1);
        self.inner.changed.notify_waiters();
        Ok(Some(pb::LeaseJobReply {
            job: Some(spec),
            attempt_id: attempt.0,
            attempt_secret: secret.0.to_vec(),
            ..Default::default()
        }))
    }

    /// Completes a spot check: its stored samples must be the job's, and
    /// their digest the one the worker sent; then the scheduler compares
    /// it with the stored run's and the verdict is recorded with its
    /// consequence in one transaction (confirmed; or both runs
    /// quarantined and the job queued again for a third worker).
    async fn complete_check_body(
        &self,
        r: pb::CompleteJobRequest,
        worker_digest: [u8; wire::SAMPLES_DIGEST_BYTES],
    ) -> Result<Response<pb::CompleteJobReply>, Status> {
        let attempt = AttemptId(r.attempt_id);
        let (job, info) = {
            let st = self.inner.state.lock().await;
            let lease = st.check_holder(attempt, &r.attempt_secret)?;
            (lease.job, st.jobs[&lease.job].clone())
        };
        let expected = info.spec.plan().n_samples();
        let chunks = self.chunks_holding(attempt, expected, r.samples).await?;
        let dir = self.inner.store.dir().to_path_buf();
        let digest = tokio::task::spawn_blocking(move || data::digest_chunks(&dir, job, &chunks))
            .await
            .map_err(|e| Status::internal(format!("spot check digest: {e}")))?
            .map_err(|e| self.storage_failed(e))?;
        if digest != worker_digest {
            tracing::warn!(
                "job {job}: spot check attempt {attempt}: the worker's digest differs from its stored samples'"
            );
            return Err(Status::failed_precondition(format!(
                "attempt {attempt}: samples_sha256 {} is not the digest of the {expected} stored samples ({}); the \
                 check is not done",
                hex(&worker_digest),
                hex(&digest)
            )));
        }
        let outcome = {
            let mut st = self.inner.state.lock().await;
            let (_, outcome) = st.sched.complete_check(attempt, digest).map_err(refused)?;
            st.attempt_collisions.remove(&attempt);
            if let crate::sched::CheckOutcome::Mismatch { .. } = outcome {
                // The job runs again: its samples will come again.
                st.uncount_resent(job, expected);
                if let Some(i) = st.jobs.get_mut(&job) {
                    i.quarantined = true;
                }
                if let Some(p) = st.points.get_mut(&info.point) {
                    p.analyzed = false;
                }
            }
            if let Some(s) = st.sweeps.get_mut(&info.sweep) {
                match outcome {
                    crate::sched::CheckOutcome::Confirmed { .. } => s.checks.confirmed += 1,
                    crate::sched::CheckOutcome::Mismatch { original, check } => {
                        s.checks.mismatches += 1;
                        s.checks.quarantined += 2;
                        push_error(
                            s,
                            format!(
                                "job {job}: spot check mismatch: worker {}'s run differs from worker {}'s; both \
                                 quarantined, the job runs again on a third worker",
                                check.worker, original.worker
                            ),
                        );
                    }
                }
            }
            outcome
        };
        let recorded = self.inner.store.record_check((attempt, job, info.sweep), outcome, unix_now()).await;
        data::remove_chunks(self.inner.store.dir(), attempt);
        recorded.map_err(|e| self.storage_failed(e))?;
        match outcome {
            crate::sched::CheckOutcome::Confirmed { original, check } => {
                tracing::info!(
                    "job {job}: spot check confirmed: worker {}'s run is bit for bit worker {}'s",
                    check.worker,
                    original.worker
                );
                metrics::counter!(crate::metrics::SPOT_CHECKS, "outcome" => "confirmed").increment(1);
            }
            crate::sched::CheckOutcome::Mismatch { original, check } => {
                tracing::warn!(
                    "job {job}: spot check MISMATCH: worker {}'s run (samples_sha256 {}) differs from worker {}'s \
                     (samples_sha256 {}); both runs quarantined, the job is queued again for a third worker",
                    check.worker,
                    hex(&check.digest),
                    original.worker,
                    hex(&original.digest)
                );
                metrics::counter!(crate::metrics::SPOT_CHECKS, "outcome" => "mismatch").increment(1);
                metrics::counter!(crate::metrics::RUNS_QUARANTINED).increment(2);
            }
        }
        self.inner.changed.notify_waiters();
        Ok(Response::new(pb::CompleteJobReply {}))
    }

    /// A spot-check attempt that ends without a verdict (the worker failed
    /// or handed it back): the check waits for a worker again, or, after
    /// `--max-attempts` failures, is given up (the run stays served,
    /// unconfirmed). The job, done, is not touched.
    async fn end_check(&self, attempt: AttemptId, failed: bool, message: &str) -> Result<(), Status> {
        let (job, retry) = {
            let mut st = self.inner.state.lock().await;
            let (job, retry) = st.sched.check_ended(attempt, failed).map_err(refused)?;
            st.attempt_collisions.remove(&attempt);
            if retry == Retry::GaveUp {
                let sweep = st.jobs[&job].sweep;
                if let Some(s) = st.sweeps.get_mut(&sweep) {
                    push_error(s, format!("job {job}: spot check given up after failures: {message}"));
                }
            }
            (job, retry)
        };
        let state = if failed { AttemptState::Failed } else { AttemptState::Lost };
        let files = self
            .inner
            .store
            .end_check_attempt((attempt, job), state, retry == Retry::GaveUp, unix_now())
            .await
            .map_err(|e| self.storage_failed(e))?;
        data::remove_files(self.inner.store.dir(), &files);
        data::remove_chunks(self.inner.store.dir(), attempt);
        match retry {
            Retry::GaveUp => {
                tracing::warn!("job {job}: spot check attempt {attempt} failed ({message}); check given up")
            }
            Retry::Requeued => {
                tracing::info!("job {job}: spot check attempt {attempt} ended ({message}); it waits for a worker again")
            }
        }
        self.inner.changed.notify_waiters();
        Ok(())
    }

    /// A lease whose write the store refused: taken back (the job queued
    /// at the front, the attempt not counted), and a storage error pauses
    /// leasing. The worker gets the storage error (UNAVAILABLE).
    async fn lease_not_recorded(&self, job: JobId, attempt: AttemptId, e: CoordinatorError) -> Status {
        {
            let mut st = self.inner.state.lock().await;
            st.sched.take_back(job, attempt);
        }
        tracing::warn!("job {job}: attempt {attempt} not recorded ({e}); the job stays queued, not counted");
        self.inner.changed.notify_waiters();
        let e = self.storage_failed(e);
        if e.cannot_write() {
            return e.into();
        }
        Status::unavailable(crate::error::bounded_message(&format!("storage: the lease could not be recorded: {e}")))
    }

    pub(super) async fn complete_job_body(
        &self,
        req: Request<pb::CompleteJobRequest>,
    ) -> Result<Response<pb::CompleteJobReply>, Status> {
        let r = req.into_inner();
        let attempt = AttemptId(r.attempt_id);
        let (job, info, first_sample, checks, selected) = {
            let st = self.inner.state.lock().await;
            let lease = st.check_holder(attempt, &r.attempt_secret)?;
            let info = st.jobs[&lease.job].clone();
            // Whether the job's sweep picks it for a spot check: a function
            // of its key alone (parameters, seed, engine version).
            let fraction = st.sweeps.get(&info.sweep).map_or(0.0, |s| s.verify_fraction);
            let selected = crate::spot_check::selected(&crate::store::job_key(&info.spec, info.spec.seed), fraction);
            (lease.job, info, lease.first_sample, lease.checks, selected)
        };
        let worker_digest: [u8; wire::SAMPLES_DIGEST_BYTES] = r.samples_sha256.as_slice().try_into().map_err(|_| {
            Status::invalid_argument(format!(
                "samples_sha256: {} bytes; must be the {}-byte SHA-256 of the attempt's samples",
                r.samples_sha256.len(),
                wire::SAMPLES_DIGEST_BYTES
            ))
        })?;
        if checks {
            return self.complete_check_body(r, worker_digest).await;
        }
        let expected = info.spec.plan().n_samples();
        let chunks = self.chunks_holding(attempt, expected, r.samples).await?;
        let meta = {
            let mut m = info.spec.metadata(&self.inner.cfg.git_revision);
            m.insert("job_id".into(), job.to_string());
            m.insert("sweep_id".into(), info.sweep.to_string());
            m.insert("point_id".into(), info.point.to_string());
            m.insert("replica".into(), info.replica.to_string());
            m
        };
        let dir = self.inner.store.dir().to_path_buf();
        // Beside a quarantined run of the job (never overwritten), the
        // new run takes a name of its own.
        let rel = data::run_path(info.sweep, job, info.quarantined.then_some(attempt));
        let run =
            tokio::task::spawn_blocking(move || data::assemble_run(&dir, (&rel, job), &chunks, &meta, first_sample))
                .await
                .map_err(|e| Status::internal(format!("run assembler: {e}")))?
                .map_err(|e| self.storage_failed(e))?;
        // The samples the worker says it computed must be, bit for bit,
        // those stored; otherwise the run is not kept (it is recorded
        // nowhere yet) and the job is not done.
        if run.samples_digest != worker_digest {
            data::remove_files(self.inner.store.dir(), std::slice::from_ref(&run.path));
            tracing::warn!(
                "job {job}: attempt {attempt}: the worker's samples digest differs from the stored samples'"
            );
            return Err(Status::failed_precondition(format!(
                "attempt {attempt}: samples_sha256 {} is not the digest of the {} stored samples from sample \
                 {first_sample} on ({}); the job is not done",
                hex(&worker_digest),
                expected - first_sample,
                hex(&run.samples_digest)
            )));
        }
        let summary = crate::record::JobSummary {
            samples: run.samples,
            temperature_mean: run.temperature_mean,
            collisions: r.collisions,
            wall_seconds: r.wall_seconds,
            tau_relax: r.tau_relax,
            relax_collisions: r.relax_collisions,
            momentum_max: r.momentum_max,
            overlaps: r.overlaps,
            overhead_seconds: r.overhead_seconds,
            resumed_from_sample: r.resumed_from_sample,
        };
        let checking = selected && self.inner.cfg.spot_checks;
        let (point, produced, outcome, distrusted) = {
            let mut st = self.inner.state.lock().await;
            let lease = match st.sched.complete(attempt) {
                Ok((_, lease)) => lease,
                Err(e) => {
                    // The lease went (expired or cancelled) while the run
                    // was assembled: the file is recorded nowhere.
                    drop(st);
                    data::remove_files(self.inner.store.dir(), std::slice::from_ref(&run.path));
                    return Err(refused(e));
                }
            };
            st.attempt_collisions.remove(&attempt);
            let produced = Produced { worker: lease.worker, digest: run.run_digest };
            let outcome = st.sched.judge_run(job, produced, checking);
            let distrusted = match &outcome {
                RunOutcome::Settles { odd, .. } => st.distrust(odd),
                _ => Distrusted::default(),
            };
            if outcome != RunOutcome::StillDisputed {
                *st.completing.entry(info.point).or_default() += 1;
            }
            (info.point, produced, outcome, distrusted)
        };
        if outcome == RunOutcome::StillDisputed {
            return self.run_still_disputed((attempt, job, &info), produced, &run, expected).await;
        }
        let origin = crate::store::RunOrigin {
            produced,
            check: match outcome {
                RunOutcome::AwaitsCheck => Some(lifecycle::CheckState::Pending),
                RunOutcome::Settles { .. } => Some(lifecycle::CheckState::Confirmed),
                _ if selected => Some(lifecycle::CheckState::Skipped),
                _ => None,
            },
        };
        let settled = match &outcome {
            RunOutcome::Settles { agrees_with, .. } => {
                Some(crate::store::Settled { agrees_with: *agrees_with, distrusted: &distrusted })
            }
            _ => None,
        };
        let stored = self
            .inner
            .store
            .finish_checked_job(
                (attempt, job, info.sweep),
                &summary,
                (&run.path, &run.sha256),
                origin,
                settled,
                unix_now(),
            )
            .await
            .map_err(|e| self.storage_failed(e));
        if let RunOutcome::Settles { agrees_with, odd } = &outcome {
            self.settled(job, (produced.worker, *agrees_with), odd, &distrusted).await;
        }
        let uncounted = stored.as_ref().is_err_and(CoordinatorError::cannot_write);
        // The point is analysed once its last job's row is stored: two jobs
        // of a point completing together must not let the analysis read the
        // database before the other's run file is recorded.
        let (last_stored, reopened) = {
            let mut st = self.inner.state.lock().await;
            // The database did not take the completion: the job is not
            // done after all. It goes back to the queue (from zero: its
            // chunks stay with this attempt until a completion is stored).
            // A storage error does not count the attempt (leasing is
            // paused until the directory can be written).
            let reopened = stored.is_err().then(|| {
                let retry = if uncounted {
                    st.sched.reopen_uncounted(job);
                    Retry::Requeued
                } else {
                    st.sched.reopen(job)
                };
                // It starts again from zero: every sample will come again.
                st.uncount_resent(job, expected);
                retry
            });
            let n = st.completing.entry(point).or_default();
            *n = n.saturating_sub(1);
            (*n == 0 && st.sched.point_done(point), reopened)
        };
        if let (Some(retry), Err(e)) = (reopened, &stored) {
            let msg = format!("completion not stored: {e}");
            tracing::warn!("job {job}: attempt {attempt}: {msg}");
            // The database has just refused a write; these may fail too. The
            // in-memory state already says queued (or failed), and a restart
            // re-derives the rows (a job stored as running is queued again).
            let ended = self
                .inner
                .store
                .end_attempt(
                    attempt,
                    AttemptState::Failed,
                    job,
                    lifecycle::job_status_after(retry),
                    Some(&msg),
                    unix_now(),
                )
                .await;
            if let Err(e2) = ended.and(self.drop_checkpoint(job).await) {
                tracing::error!("job {job}: recording the refused completion failed too: {e2}");
            }
            if retry == Retry::GaveUp {
                self.finish_sweep_if_done(point).await;
            }
            self.inner.changed.notify_waiters();
        }
        let attempts = stored?;
        tracing::info!("job {job}: attempt {attempt} completed ({} samples, {:.1} s)", run.samples, r.wall_seconds);
        metrics::counter!(crate::metrics::JOBS_COMPLETED).increment(1);
        // The chunk directories of every attempt at the job: this one's, and
        // the dead attempts' (chunks handed over to this attempt still live
        // there, and so might a chunk a dying worker's stream stored after
        // its lease had gone).
        for a in attempts.iter().chain(std::iter::once(&attempt)) {
            data::remove_chunks(self.inner.store.dir(), *a);
        }
        if let Some(f) = self.inner.state.lock().await.checkpoint_files.remove(&job) {
            data::remove_files(self.inner.store.dir(), &[f]);
        }
        if last_stored {
            self.schedule_analysis(point).await;
        }
        self.inner.changed.notify_waiters();
        Ok(Response::new(pb::CompleteJobReply {}))
    }

    pub(super) async fn fail_job_body(
        &self,
        req: Request<pb::FailJobRequest>,
    ) -> Result<Response<pb::FailJobReply>, Status> {
        let r = req.into_inner();
        let attempt = AttemptId(r.attempt_id);
        if r.hand_back {
            return self
                .hand_back(attempt, (WorkerId(r.worker_id), &r.worker_secret), &r.attempt_secret, &r.message)
                .await;
        }
        // While the data directory cannot be written, a retryable failure
        // (a refused completion, say) does not count toward the limit.
        let uncounted = r.retryable && self.storage_paused().is_some();
        let checks = self.inner.state.lock().await.check_holder(attempt, &r.attempt_secret)?.checks;
        if checks {
            self.end_check(attempt, !uncounted, &r.message).await?;
            return Ok(Response::new(pb::FailJobReply {}));
        }
        let (job, retry) = {
            let mut st = self.inner.state.lock().await;
            let sent = st.check_holder(attempt, &r.attempt_secret)?.samples;
            let (job, retry) = if uncounted {
                let job = st.sched.fail_uncounted(attempt).map_err(refused)?;
                (job, Retry::Requeued)
            } else {
                st.sched.fail(attempt, r.retryable).map_err(refused)?
            };
            st.uncount_resent(job, sent);
            st.attempt_collisions.remove(&attempt);
            let sweep = st.jobs[&job].sweep;
            if let Some(s) = st.sweeps.get_mut(&sweep) {
                push_error(s, format!("job {job}: {}", r.message));
            }
            (job, retry)
        };
        let job_state = lifecycle::job_status_after(retry);
        tracing::warn!("job {job}: attempt {attempt} failed (job now {}): {}", job_state.as_str(), r.message);
        self.inner
            .store
            .end_attempt(attempt, AttemptState::Failed, job, job_state, Some(&r.message), unix_now())
            .await
            .map_err(|e| self.storage_failed(e))?;
        metrics::counter!(crate::metrics::ATTEMPT_FAILURES).increment(1);
        self.drop_checkpoint(job).await?;
        if retry == Retry::GaveUp {
            metrics::counter!(crate::metrics::JOBS_FAILED).increment(1);
            let point = self.inner.state.lock().await.jobs[&job].point;
            self.finish_sweep_if_done(point).await;
        }
        self.inner.changed.notify_waiters();
        Ok(Response::new(pb::FailJobReply {}))
    }
    /// A stopping worker hands its attempt back: the job is queued again
    /// at the front, keeping its checkpoint, and the attempt does not count
    /// toward the limit. The attempt's chunks after the checkpoint are
    /// dropped by the next lease, as for any resumed job.
    /// The caller must show the attempt's secret and be the worker holding
    /// it, with that worker's credential.
    async fn hand_back(
        &self,
        attempt: AttemptId,
        (worker, credential): (WorkerId, &[u8]),
        secret: &[u8],
        message: &str,
    ) -> Result<Response<pb::FailJobReply>, Status> {
        let job = {
            let mut st = self.inner.state.lock().await;
            st.check_worker(worker, credential)?;
            let lease = st.check_holder(attempt, secret)?;
            if lease.worker != worker {
                return Err(refused(Refusal::OtherWorker { attempt, caller: worker }));
            }
            if lease.checks {
                None
            } else {
                let sent = lease.samples;
                let job = st.sched.hand_back(attempt).map_err(refused)?;
                st.uncount_resent(job, sent);
                st.attempt_collisions.remove(&attempt);
                Some(job)
            }
        };
        let Some(job) = job else {
            self.end_check(attempt, false, &format!("handed back by its worker ({message})")).await?;
            return Ok(Response::new(pb::FailJobReply {}));
        };
        let attempts = self.inner.state.lock().await.sched.job(job).map_or(0, |e| e.attempts_run());
        let note = format!("handed back by its worker ({message}); not counted as an attempt");
        self.inner.store.hand_back(attempt, job, attempts, &note, unix_now()).await?;
        tracing::info!("job {job}: attempt {attempt} {note}");
        self.inner.changed.notify_waiters();
        Ok(Response::new(pb::FailJobReply {}))
    }

    /// A disputed job's run that agrees with none of its disputed runs:
    /// quarantined too (its file stays, recorded nowhere but in the
    /// quarantine), the job queued again for a worker that ran none.
    async fn run_still_disputed(
        &self,
        (attempt, job, info): (AttemptId, JobId, &JobInfo),
        produced: Produced,
        run: &data::AssembledRun,
        expected: u64,
    ) -> Result<Response<pb::CompleteJobReply>, Status> {
        {
            let mut st = self.inner.state.lock().await;
            st.uncount_resent(job, expected);
            if let Some(i) = st.jobs.get_mut(&job) {
                i.quarantined = true;
            }
            if let Some(s) = st.sweeps.get_mut(&info.sweep) {
                s.checks.quarantined += 1;
                push_error(
                    s,
                    format!(
                        "job {job}: worker {}'s run agrees with none of the job's disputed runs: quarantined too; \
                         the job runs again on another worker",
                        produced.worker
                    ),
                );
            }
        }
        let stored = self
            .inner
            .store
            .quarantine_disputed_run((attempt, job, info.sweep), produced, (&run.path, &run.sha256), unix_now())
            .await;
        data::remove_chunks(self.inner.store.dir(), attempt);
        stored.map_err(|e| self.storage_failed(e))?;
        tracing::warn!(
            "job {job}: attempt {attempt}: worker {}'s run (samples_sha256 {}) agrees with none of the job's disputed \
             runs; quarantined ({}), the job is queued again",
            produced.worker,
            hex(&produced.digest),
            run.path
        );
        metrics::counter!(crate::metrics::RUNS_QUARANTINED).increment(1);
        self.inner.changed.notify_waiters();
        Ok(Response::new(pb::CompleteJobReply {}))
    }

    /// After a run settled a dispute (its record stored): the odd workers'
    /// leases' files removed, the outcome logged and counted.
    async fn settled(&self, job: JobId, (worker, agrees_with): (WorkerId, WorkerId), odd: &[WorkerId], d: &Distrusted) {
        let sweep = {
            let mut st = self.inner.state.lock().await;
            let sweep = st.jobs[&job].sweep;
            if let Some(s) = st.sweeps.get_mut(&sweep) {
                s.checks.confirmed += 1;
                push_error(
                    s,
                    format!(
                        "job {job}: worker {worker}'s run reproduces worker {agrees_with}'s: worker(s) {odd:?} found \
                         odd, {} of their runs quarantined and queued again; they get no more jobs",
                        d.requeued.len() + d.withdrawn.len()
                    ),
                );
            }
            sweep
        };
        for &(a, j, checks) in &d.leases {
            data::remove_chunks(self.inner.store.dir(), a);
            if !checks && let Err(e) = self.drop_checkpoint(j).await {
                tracing::warn!("job {j}: dropping the checkpoint of an odd worker's attempt {a} failed: {e}");
            }
        }
        tracing::warn!(
            "job {job} (sweep {sweep}): dispute settled: worker {worker}'s run reproduces worker {agrees_with}'s bit \
             for bit; worker(s) {odd:?} found odd: {} of their runs quarantined and queued again, {} of cancelled \
             sweeps withdrawn, {} of their attempts taken back; they are given no more jobs",
            d.requeued.len(),
            d.withdrawn.len(),
            d.leases.len()
        );
        metrics::counter!(crate::metrics::SPOT_CHECKS, "outcome" => "settled").increment(1);
        metrics::counter!(crate::metrics::WORKERS_FOUND_ODD).increment(odd.len() as u64);
        metrics::counter!(crate::metrics::RUNS_QUARANTINED).increment((d.requeued.len() + d.withdrawn.len()) as u64);
        self.inner.changed.notify_waiters();
    }

    /// Stores a job's newest checkpoint (taken after chunk `seq`, resuming at
    /// sample `samples`): the file first (its own name, written atomically),
    /// then the database row, then the previous file is removed; a crash in
    /// between leaves the older checkpoint in force, never a mismatch.
    pub(super) async fn store_checkpoint(
        &self,
        attempt: AttemptId,
        seq: u64,
        samples: u64,
        bytes: Vec<u8>,
    ) -> Result<(), CoordinatorError> {
        let Some(job) = self.inner.state.lock().await.sched.lease_of(attempt).map(|l| l.job) else { return Ok(()) };
        let rel = format!("checkpoints/job-{job}-{samples}.ckpt");
        let dir = self.inner.store.dir().to_path_buf();
        let rel2 = rel.clone();
        tokio::task::spawn_blocking(move || data::write_atomic(&dir, &rel2, &bytes))
            .await
            .map_err(|e| CoordinatorError::Storage(format!("checkpoint writer: {e}")))??;
        let resume = Resume { attempt, next_seq: seq + 1, samples };
        self.inner.store.set_checkpoint(job, resume, &rel).await?;
        if self.job_cancelled(job).await {
            // Cancelled while it was written: cancel dropped the job's
            // checkpoint before this one was recorded.
            self.inner.store.clear_checkpoint(job).await?;
            data::remove_files(self.inner.store.dir(), &[rel]);
            return Ok(());
        }
        let old = {
            let mut st = self.inner.state.lock().await;
            st.sched.set_resume(job, Some(resume));
            st.checkpoint_files.insert(job, rel.clone())
        };
        if let Some(old) = old.filter(|o| *o != rel) {
            data::remove_files(self.inner.store.dir(), &[old]);
        }
        Ok(())
    }

    /// Whether a job was cancelled (with its sweep).
    async fn job_cancelled(&self, job: JobId) -> bool {
        self.inner.state.lock().await.sched.job(job).is_some_and(|e| e.state == JobState::Cancelled)
    }

    /// Forgets a job's checkpoint (memory, database and file).
    pub(super) async fn drop_checkpoint(&self, job: JobId) -> Result<(), CoordinatorError> {
        let file = {
            let mut st = self.inner.state.lock().await;
            st.sched.set_resume(job, None);
            st.checkpoint_files.remove(&job)
        };
        self.inner.store.clear_checkpoint(job).await?;
        if let Some(f) = file {
            data::remove_files(self.inner.store.dir(), &[f]);
        }
        Ok(())
    }
}
