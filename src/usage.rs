//! Exit codes: 2 for bad input (a [`UsageError`] anywhere in the chain),
//! 1 for everything else. Errors print as one line on stderr.

use std::process::ExitCode;

/// Bad input from the user: printed as `error: {0}`, exit code 2.
#[derive(Debug)]
pub(crate) struct UsageError(pub(crate) String);

impl std::fmt::Display for UsageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UsageError {}

/// Shorthand: an `anyhow::Error` carrying a [`UsageError`].
pub(crate) fn usage(msg: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(UsageError(msg.into()))
}

/// Prints the error and picks the exit code.
pub(crate) fn report(err: &anyhow::Error) -> ExitCode {
    if err.chain().any(|e| e.downcast_ref::<UsageError>().is_some()) {
        eprintln!("error: {err}");
        ExitCode::from(2)
    } else {
        eprintln!("error: {err:#}");
        ExitCode::from(1)
    }
}
