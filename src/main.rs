use std::io::Write;
use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = vti::cli::Cli::parse();
    match vti::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        // The reader of our output went away (`vti … | head`): that is a normal way to end.
        Err(e) if e.chain().any(vti::io::is_broken_pipe) => ExitCode::SUCCESS,
        Err(e) if e.is::<vti::cli::Reported>() => ExitCode::FAILURE,
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "vti: {e:#}");
            ExitCode::FAILURE
        }
    }
}
