//! `faceret`: the command line of the faceret retargeting toolkit.

mod bench;
mod inspect;
mod live;
mod locate;
mod run;
mod tables;
#[cfg(feature = "viewer")]
mod view;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "faceret",
    version,
    about = "Facial animation retargeting between characters"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Show what a mesh, rig, animation, Live Link Face CSV or OBJ-sequence folder holds.
    Inspect(inspect::InspectArgs),
    /// Compute the 88 landmarks and the landmark pooling tables of a rest mesh.
    Tables(tables::TablesArgs),
    /// Retarget an animation of a bundle's source character onto its target character.
    Run(run::RunArgs),
    /// Retarget a face-tracking stream (Live Link Face, Face Cap) in real time; or replay a take.
    Live(live::LiveArgs),
    /// Time a model bundle: latency at batch 1, throughput at batch 64, 1 and 2 threads.
    Bench(bench::BenchArgs),
    /// Open the previewer: the source animation and its retargeted target side by side.
    #[cfg(feature = "viewer")]
    View(view::ViewCommand),
}

/// Writes to stdout; a closed pipe (`faceret inspect x --json | head`) is not an error.
pub fn emit(text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
        _ => Ok(()),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Inspect(args) => inspect::run(&args),
        Command::Tables(args) => tables::run(&args),
        Command::Run(args) => run::run(&args),
        Command::Bench(args) => bench::run(&args),
        Command::Live(args) => live::run(&args),
        #[cfg(feature = "viewer")]
        Command::View(args) => view::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
