//! `locd convert-recording IN OUT`: a recording of either format (a `LOCDREC1` file, typically) rewritten as MCAP,
//! read by `locd replay` to the same poses (docs/recording.md).

use crate::recorder::mcap_file::McapRecordingWriter;
use crate::recorder::{open_recording, up_to_truncation};
use anyhow::Context;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The recording to read (`LOCDREC1` or MCAP).
    pub input: PathBuf,
    /// The MCAP file to write; it must not exist yet.
    pub output: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let chunks = up_to_truncation(open_recording(&args.input)?);
    let file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&args.output)
        .with_context(|| format!("{}: cannot create", args.output.display()))?;
    let written = (|| -> anyhow::Result<usize> {
        let mut writer = McapRecordingWriter::create(file)?;
        let mut n = 0;
        for chunk in chunks {
            writer.write(&chunk?)?;
            n += 1;
        }
        writer.finish()?;
        Ok(n)
    })();
    match written {
        Ok(n) => {
            tracing::info!("{}: {n} chunks written", args.output.display());
            Ok(())
        }
        Err(e) => {
            // No half-converted file is left to be mistaken for the whole recording.
            let _ = std::fs::remove_file(&args.output);
            Err(e.context(format!(
                "converting {} to {}",
                args.input.display(),
                args.output.display()
            )))
        }
    }
}
