//! `faceret-viewer`: the previewer on its own (the same as `faceret view`).

use std::process::ExitCode;

use clap::Parser;

#[derive(Parser)]
#[command(
    name = "faceret-viewer",
    version,
    about = "Show a source animation and its retargeted target side by side"
)]
struct Cli {
    #[command(flatten)]
    view: faceret_viewer::ViewArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match faceret_viewer::run(cli.view) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
