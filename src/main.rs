//! The `gridnav` binary: parse the command line, dispatch to [`cli`], and turn an error into
//! one line on stderr and an exit code (2 bad input, 1 otherwise).

mod cli;

use clap::{CommandFactory, FromArgMatches};

fn main() {
    // Mesa's software drivers print "XDG_RUNTIME_DIR is invalid or not set" on every device
    // open without it; point it at the temp folder (before any thread starts).
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    }
    let matches = match cli::Cli::command().try_get_matches() {
        Ok(m) => m,
        Err(e) if !e.use_stderr() => e.exit(), // --help, --version
        Err(e) => {
            eprintln!("{}", clap_one_line(&e.to_string()));
            std::process::exit(2);
        }
    };
    let parsed = match cli::Cli::from_arg_matches(&matches) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("{}", clap_one_line(&e.to_string()));
            std::process::exit(2);
        }
    };
    if let Err(e) = cli::run(parsed, &matches) {
        eprintln!("error: {}", cli::one_line(&e));
        std::process::exit(cli::exit_code(&e));
    }
}

/// clap's message up to its usage block, on one line: "error: the following required arguments
/// were not provided: --map <MAP>".
fn clap_one_line(text: &str) -> String {
    let body: Vec<&str> = text
        .lines()
        .take_while(|l| !l.starts_with("Usage:"))
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with("For more information"))
        .collect();
    if body.is_empty() {
        "error: bad arguments (see --help)".into()
    } else {
        body.join(" ")
    }
}
