//! One module per subcommand.

pub(crate) mod alloc;
pub(crate) mod analyze;
pub(crate) mod extrapolate;
pub(crate) mod figures;
pub(crate) mod http;
pub(crate) mod logs;
pub(crate) mod results;
pub(crate) mod runner;
pub(crate) mod simulate;
pub(crate) mod theory;
pub(crate) mod workers;
