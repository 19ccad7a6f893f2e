//! Subcommands. Adding one is a file here and one line in `Command`.

mod fidelity;
mod flow_bench;
pub mod noise_sweep;
mod render;
mod report;
pub mod reproduce;
pub mod run;
mod scenes;
pub mod shared;
mod train;
mod tune;

use std::ffi::OsString;

use clap::{Parser, Subcommand};

use crate::error::CliError;

/// The `mpcvs` command line, parsed.
#[derive(Parser)]
#[command(
    name = "mpcvs",
    version,
    about = "Deep model-predictive visual servoing toolkit"
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List every built-in scene with its split and initial error.
    Scenes(scenes::ScenesArgs),
    /// Render the initial or goal view: rgb.png, depth.pfm, depth.png, pose.json.
    Render(render::RenderArgs),
    /// Flow from the initial to the goal view (exact or estimated): flow.flo, flow.png, valid.png.
    Flow(render::FlowArgs),
    /// A PNG grid of an episode: initial, goal, |initial - goal|.
    Episode(render::EpisodeArgs),
    /// Run one agent on one episode: steps.csv, summary.json, final.png (and episode.gif with --video).
    Run(run::RunArgs),
    /// Every agent on every benchmark episode: table.md/csv and figures (resumable).
    Reproduce(reproduce::ReproduceArgs),
    /// Rebuild table.md/csv and the figures from every finished episode under DIR/runs.
    Report(report::ReportArgs),
    /// Every deviation from the paper, each measured by an ablation: fidelity.md/csv.
    Fidelity(fidelity::FidelityArgs),
    /// Flow estimators against the exact flow, and flow depth: flow_bench.md/csv.
    FlowBench(flow_bench::FlowBenchArgs),
    /// The robustness sweep: perturbation models over levels and seeds: noise.md/csv/png.
    NoiseSweep(noise_sweep::NoiseSweepArgs),
    /// Tune every agent's main gain on training scenes, one procedure for all.
    Tune(tune::TuneArgs),
    /// List the registered agents.
    Agents,
    /// Train a learned component (pose-regression): weights, loss.png, metrics.json.
    Train(train::TrainArgs),
}

/// Run the parsed command.
pub fn run(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Scenes(a) => scenes::run(&a),
        Command::Render(a) => render::run_render(&a),
        Command::Flow(a) => render::run_flow(&a),
        Command::Episode(a) => render::run_episode(&a),
        Command::Run(a) => run::run(&a),
        Command::Train(a) => train::run(&a),
        Command::Reproduce(a) => reproduce::run(&a),
        Command::Report(a) => report::run(&a),
        Command::Fidelity(a) => fidelity::run(&a),
        Command::FlowBench(a) => flow_bench::run(&a),
        Command::Tune(a) => tune::run(&a),
        Command::NoiseSweep(a) => noise_sweep::run(&a),
        Command::Agents => {
            for e in mpcvs_agents::REGISTRY {
                println!("{:<16} {}", e.name, e.summary);
            }
            Ok(())
        }
    }
}

/// The `mpcvs` command line on `args` (the program name first): parses, runs,
/// prints errors as `mpcvs: error: ...`, and gives the process's exit code
/// (0 success, 1 a failed command, 2 a command line clap refused).
pub fn main<I, T>(args: I) -> u8
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => {
            // Help and version go to stdout with success, misuse to stderr.
            let _ = e.print();
            return if e.use_stderr() { 2 } else { 0 };
        }
    };
    match run(cli) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("mpcvs: error: {e}");
            1
        }
    }
}
