//! `ibt export TABLE --format c -o DIR`: the explicit law as C source.

use crate::Failure;
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Format {
    /// `ibt_table.h` and `ibt_table.c`: C99, static arrays, no allocation.
    C,
}

#[derive(clap::Args)]
pub struct Args {
    /// A table file written by `ibt generate`.
    table: PathBuf,
    /// What to write.
    #[arg(long, value_enum, default_value = "c")]
    format: Format,
    /// The folder to write into (created if missing).
    #[arg(short = 'o', long, value_name = "DIR")]
    output: PathBuf,
}

/// `text` to `path` under a temporary name, then renamed.
fn write_atomic(path: &Path, text: &str) -> Result<(), Failure> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text)
        .and_then(|_| std::fs::rename(&tmp, path))
        .map_err(|e| Failure::Input(format!("cannot write {}: {e}", path.display())))
}

pub fn run(args: &Args) -> Result<(), Failure> {
    let (table, _) = crate::inspect::load_certified(&args.table)?;
    let Format::C = args.format;
    std::fs::create_dir_all(&args.output)
        .map_err(|e| Failure::Input(format!("cannot create {}: {e}", args.output.display())))?;
    let (header, source) = ibt::explicit::export::c_files(&table);
    let (h, c) = (
        args.output.join("ibt_table.h"),
        args.output.join("ibt_table.c"),
    );
    write_atomic(&h, &header)?;
    write_atomic(&c, &source)?;
    println!(
        "wrote {} and {} ({} regions, {} bytes of C)",
        h.display(),
        c.display(),
        table.regions.len(),
        header.len() + source.len()
    );
    Ok(())
}
