//! Typed ids: a `JobId` cannot be passed where an `AttemptId` is expected.

macro_rules! typed_id {
    ($($(#[$doc:meta])* $name:ident),* $(,)?) => {$(
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub struct $name(pub u64);

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                write!(f, "{}", self.0)
            }
        }
    )*};
}

typed_id!(
    /// A submitted sweep.
    SweepId,
    /// A parameter point of a sweep.
    PointId,
    /// One run (point, replica).
    JobId,
    /// One try at running a job.
    AttemptId,
    /// A registered worker.
    WorkerId,
);
