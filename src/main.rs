//! The `odoless` command line.

fn main() -> std::process::ExitCode {
    odoless::cli::main()
}
