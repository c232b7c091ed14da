//! The `lcv` command-line tool.

fn main() {
    std::process::exit(lcv::cli::main());
}
