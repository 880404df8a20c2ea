//! How every coi process starts and ends, so the supervisor can read its exit status.

use std::fmt::Display;
use std::process::ExitCode;

/// Exit status of a process that refuses to start over a problem a restart cannot fix (a
/// missing Python package, a bad weights file): the supervisor does not retry it. 78 is
/// sysexits' `EX_CONFIG`.
pub const EXIT_SETUP: u8 = 78;

/// Exit status of `coi run` ended by Ctrl-C or SIGTERM, after writing its partial results:
/// 128 + SIGINT, as a shell reports a command that Ctrl-C stopped.
pub const EXIT_INTERRUPTED: u8 = 130;

/// iceoryx2 logs errors only, unless its `IOX2_LOG_LEVEL` says otherwise.
pub fn init_logging() {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
}

/// Ends `process`'s `main`: on failure prints `process: error: ` and the whole error chain
/// (`{:#}`), and exits with [`EXIT_SETUP`] where `setup` says a restart cannot help, else 1.
pub fn exit_code<E: Display>(
    process: &str,
    result: Result<(), E>,
    setup: impl FnOnce(&E) -> bool,
) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{process}: error: {e:#}");
            ExitCode::from(if setup(&e) { EXIT_SETUP } else { 1 })
        }
    }
}
