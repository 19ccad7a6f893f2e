//! `mpcvs`: the command line of the mpcvs toolkit.

use std::process::ExitCode;

fn main() -> ExitCode {
    ExitCode::from(mpcvs_experiments::commands::main(std::env::args_os()))
}
