//! `dcm-keys`: generate and check the robots' link keys (protocol v2).
//!
//! * `dcm-keys generate --site config/site.toml` — a key for every robot of the site, in the
//!   site's key folder (`key_dir`, default `<state_dir>/keys`); existing keys are kept unless
//!   `--force`.
//! * `dcm-keys generate --dir DIR --ids 0,1,2` — the same for a folder and ids.
//! * `dcm-keys check --site ...` / `--dir DIR --ids ...` — loads every key as the daemons do
//!   (mode 0600, owner) and reports.
//!
//! * `dcm-keys operator --site config/site.toml` (or `--out FILE`) — the operator's key,
//!   `<key_dir>/operator.key`, that signs task requests over Zenoh; give it to
//!   `dcm-gateway remote --operator-key FILE` on the operator's host (the gateway reads the
//!   same file).
//!
//! Provision a robot by copying its one file, e.g.
//! `install -m 600 keys/robot-3.key robot3:/etc/dcm/robot.key`, and start it with
//! `dcm-robot --key-file /etc/dcm/robot.key`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use dcm_keys::{
    key_path, load_key, operator_key_path, provision, provision_operator, site_key_dir,
};

#[derive(Parser)]
#[command(
    name = "dcm-keys",
    version,
    about = "Generate and check dcm link keys (protocol v2)"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Args)]
struct Target {
    /// Site file: its robots' ids and its key folder.
    #[arg(long, conflicts_with = "dir")]
    site: Option<PathBuf>,
    /// Key folder (with --ids).
    #[arg(long, requires = "ids")]
    dir: Option<PathBuf>,
    /// Robot ids, comma-separated, ranges allowed (`0-4,7`).
    #[arg(long)]
    ids: Option<String>,
}

#[derive(Subcommand)]
enum Cmd {
    /// Generate a key (OS RNG) for every robot that has none.
    Generate {
        #[command(flatten)]
        target: Target,
        /// Replace existing keys (the robots then need their new files).
        #[arg(long)]
        force: bool,
    },
    /// Generate the operator's key (signs task requests over Zenoh).
    Operator {
        /// Site file: the key goes to `<key_dir>/operator.key`.
        #[arg(long, conflicts_with = "out")]
        site: Option<PathBuf>,
        /// The key file to write.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Replace an existing key (the operator then needs the new file).
        #[arg(long)]
        force: bool,
    },
    /// Load every key as the daemons do and report.
    Check {
        #[command(flatten)]
        target: Target,
    },
}

fn parse_ids(text: &str) -> Result<Vec<u16>> {
    let mut ids = vec![];
    for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        if let Some((a, b)) = part.split_once('-') {
            let (a, b): (u16, u16) = (a.trim().parse()?, b.trim().parse()?);
            if a > b {
                bail!("empty range {part}");
            }
            ids.extend(a..=b);
        } else {
            ids.push(part.parse().with_context(|| format!("robot id `{part}`"))?);
        }
    }
    if ids.contains(&dcm_wire::BROADCAST_ID) {
        bail!("65535 is not a robot id");
    }
    Ok(ids)
}

fn resolve(t: &Target) -> Result<(PathBuf, Vec<u16>)> {
    if let Some(site) = &t.site {
        let s = dcm_config::Site::load(site).with_context(|| format!("site {}", site.display()))?;
        let ids = s.config.robots.iter().map(|r| r.id).collect();
        return Ok((site_key_dir(&s), ids));
    }
    match (&t.dir, &t.ids) {
        (Some(d), Some(ids)) => Ok((d.clone(), parse_ids(ids)?)),
        _ => bail!("give --site FILE, or --dir DIR with --ids"),
    }
}

fn main() -> Result<()> {
    match Cli::parse().cmd {
        Cmd::Generate { target, force } => {
            let (dir, ids) = resolve(&target)?;
            let written = provision(&dir, &ids, force)?;
            for p in &written {
                println!("wrote {}", p.display());
            }
            println!(
                "{} of {} keys generated in {} ({} kept)",
                written.len(),
                ids.len(),
                dir.display(),
                ids.len() - written.len()
            );
        }
        Cmd::Operator { site, out, force } => {
            let path = match (site, out) {
                (_, Some(p)) => p,
                (Some(s), None) => {
                    let s = dcm_config::Site::load(&s)
                        .with_context(|| format!("site {}", s.display()))?;
                    operator_key_path(&site_key_dir(&s))
                }
                (None, None) => bail!("give --site FILE or --out FILE"),
            };
            provision_operator(&path, force)?;
            load_key(&path)?;
            println!("wrote {} (mode 0600)", path.display());
        }
        Cmd::Check { target } => {
            let (dir, ids) = resolve(&target)?;
            let mut bad = 0;
            for id in ids {
                let p = key_path(&dir, id);
                match load_key(&p) {
                    Ok(_) => println!("ok   {}", p.display()),
                    Err(e) => {
                        bad += 1;
                        println!("bad  {e}");
                    }
                }
            }
            if bad > 0 {
                bail!("{bad} key(s) unusable");
            }
        }
    }
    Ok(())
}
