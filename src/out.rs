//! Standard output that a reader may cut short (`granflux results DIR |
//! head -1`): std's `println!` panics when the pipe is closed.

/// `println!` that ends the process quietly with status 0 when the reader
/// has closed the pipe (as ripgrep does); any other write error panics, as
/// with `println!`. A module imports it as `println` (`use crate::outln as
/// println;`), so its printing code reads as usual.
#[macro_export]
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::out::line(format_args!($($arg)*))
    };
}

/// One line on stdout (see [`outln!`]).
pub(crate) fn line(args: std::fmt::Arguments<'_>) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_fmt(args).and_then(|()| out.write_all(b"\n")) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
        Err(e) => panic!("failed printing to stdout: {e}"),
    }
}
