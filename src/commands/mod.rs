//! One module per subcommand.

mod render;
mod scenario;
mod synth;

use crate::cli::{Cli, Command};

/// Runs the parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Synth(args) => synth::run(&args, cli.json),
        Command::Render(args) => render::run(&args, cli.json),
        Command::Scenario(cmd) => scenario::run(&cmd, cli.json),
    }
}
