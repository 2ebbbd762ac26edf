//! Exit codes: 2 for bad input (a [`UsageError`] anywhere in the chain),
//! 130 for a command the user interrupted ([`Interrupted`]), 0 for output
//! whose reader went away (a closed pipe, `| head`), 1 for everything
//! else. Errors print as one line on stderr.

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

/// The user stopped the command with Ctrl-C: printed as `error: {0}`, exit
/// code 130 (128 + SIGINT, what a shell reports for a process the signal
/// ended).
#[derive(Debug)]
pub(crate) struct Interrupted(pub(crate) String);

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Interrupted {}

/// Shorthand: an `anyhow::Error` carrying a [`UsageError`].
pub(crate) fn usage(msg: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(UsageError(msg.into()))
}

/// Prints the error and picks the exit code.
pub(crate) fn report(err: &anyhow::Error) -> ExitCode {
    let broken_pipe = |e: &(dyn std::error::Error + 'static)| {
        e.downcast_ref::<std::io::Error>().is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe)
    };
    if err.chain().any(broken_pipe) {
        // The reader has what it wanted (`granflux pull 1 --out - | head`).
        return ExitCode::SUCCESS;
    }
    if err.chain().any(|e| e.downcast_ref::<Interrupted>().is_some()) {
        eprintln!("error: {err}");
        return ExitCode::from(130);
    }
    if err.chain().any(|e| e.downcast_ref::<UsageError>().is_some()) {
        eprintln!("error: {err}");
        ExitCode::from(2)
    } else {
        eprintln!("error: {err:#}");
        ExitCode::from(1)
    }
}
