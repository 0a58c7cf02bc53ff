//! The `flexid` command line; it lives in the library, as `flexid::cli`.

fn main() -> std::process::ExitCode {
    flexid::cli::main()
}
