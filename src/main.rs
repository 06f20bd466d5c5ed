//! The `squall` binary: parse the command line, run, map the outcome to an exit code
//! (0 ok, 1 a study criterion failed, 2 error).

mod cli;

fn main() -> std::process::ExitCode {
    std::process::ExitCode::from(cli::main())
}
