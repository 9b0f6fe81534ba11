//! One module per subcommand.

mod bench;
mod chart;
mod localize;
mod map;
mod models;
mod progress;
mod render;
mod scenario;
mod sweep;
mod synth;
mod train;

use crate::cli::{Cli, Command};

/// Runs the parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Synth(args) => synth::run(&args, cli.json),
        Command::Render(args) => render::run(&args, cli.json),
        Command::Scenario(cmd) => scenario::run(&cmd, cli.json),
        Command::Map(args) => map::map(&args, cli.json),
        Command::Localize(args) => localize::localize(&args, cli.json),
        Command::Eval(args) => localize::eval(&args, cli.json),
        Command::Run(args) => localize::run(&args, cli.json),
        Command::Sweep(args) => sweep::run(&args, cli.json),
        Command::Bench(args) => bench::run(&args, cli.json),
        Command::Train(cmd) => train::run(&cmd, cli.json),
        Command::Chart(args) => chart::run(&args, cli.json),
        Command::Methods(args) => localize::methods(&args, cli.json),
    }
}
