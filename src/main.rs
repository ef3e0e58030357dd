//! The `flinch` command: parse arguments, load, dispatch, map errors to exit codes.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use flinch::config::Config;
use flinch::inspect::{CheckReport, SkeletonReport};
use flinch::skeleton::Skeleton;

#[derive(Parser)]
#[command(
    name = "flinch",
    version,
    about = "Real-time controller giving servo humanoid puppets human reflexes"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Validate a puppet configuration and print its servo mapping.
    Check {
        /// Puppet file (default: the built-in config/loa1-puppet.toml).
        config: Option<PathBuf>,
        /// Check the puppet on this H-Anim model (X3D or VRML97) instead of its own skeleton.
        #[arg(long)]
        skeleton: Option<PathBuf>,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Print the joints read from an H-Anim model file.
    Skeleton {
        /// X3D (.x3d) or VRML97 (.wrl) model.
        file: PathBuf,
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("flinch: {err:#}");
            ExitCode::from(2)
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Check {
            config,
            skeleton,
            json,
        } => {
            let config = match config {
                Some(path) => Config::load(&path, skeleton.as_deref())?,
                None => Config::default_puppet(skeleton.as_deref())?,
            };
            let report = CheckReport::new(&config);
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", report.to_table());
            }
        }
        Command::Skeleton { file, json } => {
            let skeleton = Skeleton::from_file(&file)?;
            let report = SkeletonReport::new(&skeleton);
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", report.to_table());
            }
        }
    }
    Ok(())
}
