//! `faceret view`: the previewer (crate `faceret-viewer`), the same as `faceret-viewer`.

use clap::Args;

#[derive(Args)]
pub struct ViewCommand {
    #[command(flatten)]
    pub view: faceret_viewer::ViewArgs,
}

pub fn run(args: ViewCommand) -> anyhow::Result<()> {
    faceret_viewer::run(args.view)
}
