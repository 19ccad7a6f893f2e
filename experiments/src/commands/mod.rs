//! Subcommands. Adding one is a file here and one line in [`Command`].

mod render;
mod reproduce;
mod run;
mod scenes;
mod train;

use clap::{Parser, Subcommand};

use crate::error::CliError;

#[derive(Parser)]
#[command(name = "mpcvs", version, about = "Deep model-predictive visual servoing toolkit")]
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
    /// Exact flow from the initial to the goal view: flow.flo, flow.png, valid.png.
    Flow(render::FlowArgs),
    /// A PNG grid of an episode: initial, goal, |initial - goal|.
    Episode(render::EpisodeArgs),
    /// Run one agent on one episode: steps.csv, summary.json, final.png.
    Run(run::RunArgs),
    /// Every agent on every benchmark episode: table.md/csv and figures (resumable).
    Reproduce(reproduce::ReproduceArgs),
    /// List the registered agents.
    Agents,
    /// Train a learned component (pose-regression): weights, loss.png, metrics.json.
    Train(train::TrainArgs),
}

pub fn run(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Scenes(a) => scenes::run(&a),
        Command::Render(a) => render::run_render(&a),
        Command::Flow(a) => render::run_flow(&a),
        Command::Episode(a) => render::run_episode(&a),
        Command::Run(a) => run::run(&a),
        Command::Train(a) => train::run(&a),
        Command::Reproduce(a) => reproduce::run(&a),
        Command::Agents => {
            for e in mpcvs_agents::REGISTRY {
                println!("{:<16} {}", e.name, e.summary);
            }
            Ok(())
        }
    }
}
