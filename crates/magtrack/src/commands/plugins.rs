//! `magtrack plugins`: every registered plugin by kind.

use crate::error::{CliError, Result};
use magtrack_core::catalog;

pub fn run(json: bool) -> Result<()> {
    let all = catalog::plugins();
    if json {
        let text = serde_json::to_string_pretty(&all).map_err(CliError::runtime)?;
        println!("{text}");
        return Ok(());
    }
    let mut kind = None;
    for plugin in all {
        if kind != Some(plugin.kind) {
            kind = Some(plugin.kind);
            println!("{}:", plugin.kind.name());
        }
        println!("  {:<22} {}", plugin.name, plugin.summary);
        for key in plugin.keys {
            println!(
                "      {:<18} {:<18} default {:<14} {}",
                key.name, key.kind, key.default, key.doc
            );
        }
        if !plugin.example.is_empty() {
            println!("      example: {}", plugin.example_table());
        }
    }
    Ok(())
}
