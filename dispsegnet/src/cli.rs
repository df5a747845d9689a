//! What the programs in `src/bin` share.

use std::process::ExitCode;

/// The exit status of a program's `run`: success, or failure after one line
/// on stderr naming what is wrong. (anyhow's own `Termination` would print
/// the error chain over several lines, and a backtrace when RUST_BACKTRACE
/// is set.)
pub fn exit_code(result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
