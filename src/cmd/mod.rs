//! One module per subcommand, and the pieces several share (`client`:
//! reaching a coordinator; `progress`: a sweep's status as users see it;
//! `logs`, `http`).

pub(crate) mod alloc;
pub(crate) mod analyze;
pub(crate) mod cancel;
pub(crate) mod client;
pub(crate) mod coordinator;
pub(crate) mod extrapolate;
pub(crate) mod figures;
pub(crate) mod http;
pub(crate) mod klimit;
pub(crate) mod logs;
pub(crate) mod progress;
pub(crate) mod pull;
pub(crate) mod results;
pub(crate) mod retry;
pub(crate) mod run;
pub(crate) mod simulate;
pub(crate) mod status;
pub(crate) mod submit;
pub(crate) mod theory;
pub(crate) mod watch;
pub(crate) mod worker;
pub(crate) mod workers;
