use std::io::Write;
use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    vti::allocator::keep_freed_blocks();
    let cli = vti::cli::Cli::parse();
    match vti::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        // The reader of our output went away (`vti … | head`): that is a normal way to end.
        Err(e) if e.chain().any(vti::io::is_broken_pipe) => ExitCode::SUCCESS,
        Err(e) if e.is::<vti::cli::Reported>() => ExitCode::FAILURE,
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "vti: {}", one_line(&e));
            ExitCode::FAILURE
        }
    }
}

/// The error and its causes joined by ": ", leaving out a cause that the message before it
/// already spells out (the library's errors name their source in their own text).
fn one_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if line.contains(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line
}
