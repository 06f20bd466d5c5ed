//! The command line (the only edge that touches argv, files, the terminal and exit codes):
//! `run`, `check`, `backends`, `bench`.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::Context;
use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

use squall::report::json::{Provenance, fnv1a64};
use squall::run::{self, RunOptions, StageProgress};
use squall::sim::Progress;

#[derive(Parser)]
#[command(
    name = "squall",
    version,
    about = "Monte Carlo robustness analysis of flight control laws"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum BackendChoice {
    /// GPU when a hardware adapter is present, else CPU (this build: CPU).
    Auto,
    /// The rayon CPU backend (f64 reference).
    Cpu,
}

#[derive(Clone, Copy, ValueEnum)]
enum PrecisionChoice {
    F32,
    F64,
}

#[derive(Subcommand)]
enum Command {
    /// Run a study: design, Monte Carlo, statistics, report.
    Run {
        /// Study file (TOML).
        study: PathBuf,
        /// Backend.
        #[arg(long, value_enum, default_value = "auto")]
        backend: BackendChoice,
        /// Override the number of samples.
        #[arg(long)]
        samples: Option<usize>,
        /// Override the seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Output folder (default out/<study name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Validate a study and print the plan size, memory and a time estimate.
    Check {
        /// Study file (TOML).
        study: PathBuf,
    },
    /// List the simulation backends of this build.
    Backends,
    /// Throughput benchmarks.
    Bench {
        #[command(subcommand)]
        which: BenchCommand,
    },
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Batched dense LTI systems driven by a 1-cos gust (prints one JSON line).
    Lti {
        /// States per system.
        #[arg(long, default_value_t = 40)]
        states: usize,
        /// Systems.
        #[arg(long, default_value_t = 2048)]
        samples: usize,
        /// Steps.
        #[arg(long, default_value_t = 2000)]
        steps: usize,
        /// Precision.
        #[arg(long, value_enum, default_value = "f32")]
        precision: PrecisionChoice,
        /// Seed of the random systems.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Closed-loop QP-in-the-loop throughput of a study's MPC controllers (prints JSON lines).
    Qp {
        /// Study file (TOML).
        study: PathBuf,
        /// Samples to run.
        #[arg(long, default_value_t = 64)]
        samples: usize,
    },
}

struct Bars;

struct Bar(ProgressBar);

impl Progress for Bar {
    fn inc(&self, n: u64) {
        self.0.inc(n);
    }
}

impl Drop for Bar {
    fn drop(&mut self) {
        self.0.finish();
    }
}

impl StageProgress for Bars {
    fn stage(&self, name: &str, total: u64) -> Box<dyn Progress + '_> {
        let bar = ProgressBar::new(total);
        let style = ProgressStyle::with_template("{prefix:>10} [{bar:30}] {pos}/{len} {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> ");
        bar.set_style(style);
        bar.set_prefix(name.to_string());
        Box::new(Bar(bar))
    }
}

fn threads_pool(threads: Option<usize>) -> anyhow::Result<usize> {
    if let Some(t) = threads {
        if t == 0 {
            anyhow::bail!("--threads must be at least 1");
        }
        rayon::ThreadPoolBuilder::new().num_threads(t).build_global().context("thread pool")?;
    }
    Ok(rayon::current_num_threads())
}

fn git_revision() -> Option<String> {
    let out = std::process::Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// Reads and validates a study; model files resolve relative to the study's folder.
fn load(path: &Path) -> anyhow::Result<squall::study::Study> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let read = |rel: &str| {
        let p = base.join(rel);
        std::fs::read(&p).map_err(|e| format!("cannot read {}: {e}", p.display()))
    };
    Ok(squall::study::parse(&path.display().to_string(), &text, &read)?)
}

fn cmd_run(
    study_path: &Path,
    backend: BackendChoice,
    opts: RunOptions,
    out: Option<PathBuf>,
    threads: Option<usize>,
) -> anyhow::Result<u8> {
    let start = Instant::now();
    let threads = threads_pool(threads)?;
    let text =
        std::fs::read(study_path).with_context(|| format!("reading {}", study_path.display()))?;
    let study = Arc::new(load(study_path)?);
    match backend {
        BackendChoice::Auto => eprintln!("backend: cpu (this build has no GPU backend yet)"),
        BackendChoice::Cpu => eprintln!("backend: cpu"),
    }
    eprintln!("study `{}`: {} threads", study.name, threads);
    let results = run::run(study.clone(), &opts, &Bars)?;
    let dir = out.unwrap_or_else(|| PathBuf::from("out").join(&study.name));
    let provenance = Provenance {
        git_revision: git_revision(),
        study_hash: fnv1a64(&text),
        study_path: study_path.display().to_string(),
        threads,
        wall_s: start.elapsed().as_secs_f64(),
        command: std::env::args().collect::<Vec<_>>().join(" "),
    };
    let files = squall::report::render_all(&results, &provenance);
    squall::report::write::write_folder(&dir, &files)?;
    for c in &results.controllers {
        eprintln!(
            "  {:<16} failures {}/{}  (p_fail {:.4}, 95% CI [{:.4}, {:.4}])",
            c.name,
            c.stability.unstable,
            c.stability.samples,
            c.stability.p_fail,
            c.stability.ci95.0,
            c.stability.ci95.1
        );
    }
    for c in &results.claims {
        eprintln!("  claim {}: {}", if c.holds { "holds" } else { "does NOT hold" }, c.check.text);
    }
    eprintln!(
        "wrote {} ({} files) in {:.2} s",
        dir.display(),
        files.len(),
        start.elapsed().as_secs_f64()
    );
    if results.criteria_met() {
        Ok(0)
    } else {
        for c in results.criteria.iter().filter(|c| !c.holds) {
            let measured = squall::report::markdown::with_unit(c.measured, &c.check.unit);
            eprintln!("criterion FAILED: {} (measured {measured})", c.check.text);
        }
        Ok(1)
    }
}

fn cmd_check(path: &Path) -> anyhow::Result<u8> {
    let study = load(path)?;
    let size = run::plan_size(&study, &RunOptions::default());
    let designs = run::design_nominal(&study)?;
    let rate = run::estimate_rate(&study, &designs)?;
    let sample_steps = (size.samples * size.controllers * size.steps) as f64;
    println!("study `{}` is valid", study.name);
    println!(
        "plan: {} parameter samples × {} scenarios = {} samples, × {} controllers, {} steps each ({:.3e} sample-steps)",
        size.parameter_samples,
        size.scenarios,
        size.samples,
        size.controllers,
        size.steps,
        sample_steps
    );
    println!(
        "memory: {:.1} MiB of per-sample results",
        size.result_bytes as f64 / (1 << 20) as f64
    );
    for c in &designs {
        let qp = c
            .qp_size
            .map_or(String::new(), |(v, k)| format!(", QP {v} variables × {k} constraints"));
        println!(
            "controller `{}`: {} every {} step(s) ({} s){qp}",
            c.name,
            c.kind,
            c.period_steps,
            c.period_steps as f64 * study.sim.dt_s
        );
    }
    let threads = rayon::current_num_threads() as f64;
    println!(
        "time estimate: {:.1} s on {} threads (nominal runs measured at {:.3e} sample-steps/s per thread)",
        sample_steps / (rate * threads),
        threads,
        rate
    );
    Ok(0)
}

fn cmd_bench(which: BenchCommand) -> anyhow::Result<u8> {
    match which {
        BenchCommand::Lti { states, samples, steps, precision, seed, threads } => {
            threads_pool(threads)?;
            if states == 0 || samples == 0 || steps == 0 {
                anyhow::bail!("--states, --samples and --steps must be positive");
            }
            let cfg = squall::bench::LtiBenchConfig {
                states,
                samples,
                steps,
                f32: matches!(precision, PrecisionChoice::F32),
                seed,
            };
            println!("{}", squall::bench::run_lti_bench(&cfg));
        }
        BenchCommand::Qp { study, samples } => {
            let study = Arc::new(load(&study)?);
            for line in run::bench_qp(study, samples)? {
                println!("{line}");
            }
        }
    }
    Ok(0)
}

/// Runs the command line; returns the exit code.
pub fn main() -> u8 {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run { study, backend, samples, seed, out, threads } => {
            cmd_run(&study, backend, RunOptions { samples, seed }, out, threads)
        }
        Command::Check { study } => cmd_check(&study),
        Command::Backends => {
            println!("cpu\tavailable\trayon, f64 reference; Clarabel for QP laws");
            println!("gpu\tnot built\tthe wgpu backend is a later issue");
            Ok(0)
        }
        Command::Bench { which } => cmd_bench(which),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            2
        }
    }
}
