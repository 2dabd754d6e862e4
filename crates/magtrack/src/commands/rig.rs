//! `magtrack rig`: the resolved rig as JSON.

use crate::error::{CliError, Result};

pub fn run(config: Option<&std::path::Path>) -> Result<()> {
    let rig = crate::load_rig(config)?;
    crate::warn_about(&rig);
    let text = serde_json::to_string_pretty(&rig.to_json()).map_err(CliError::runtime)?;
    println!("{text}");
    Ok(())
}
