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
use squall::sim::gpu::{AdapterPolicy, choose_adapter, enumerate_adapters};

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
    /// A hardware GPU adapter when there is one, else the batched CPU kernels.
    Auto,
    /// The batched CPU kernels (QP laws in f64, also in an f32 run).
    Cpu,
    /// The scalar f64 reference for every controller.
    CpuScalar,
    /// A wgpu adapter, software adapters included; exit 2 when there is none.
    Gpu,
}

impl BackendChoice {
    fn lib(self) -> squall::sim::BackendChoice {
        use squall::sim::BackendChoice as B;
        match self {
            Self::Auto => B::Auto,
            Self::Cpu => B::Cpu,
            Self::CpuScalar => B::CpuScalar,
            Self::Gpu => B::Gpu,
        }
    }
}

/// Where `bench lti` runs.
#[derive(Clone, Copy, ValueEnum)]
enum BenchBackend {
    /// The CPU kernel of sim/cpu/lti.rs.
    Cpu,
    /// The WGSL kernel (shaders/lti_step.wgsl) on the best wgpu adapter, software included.
    Gpu,
}

#[derive(Clone, Copy, ValueEnum)]
enum PrecisionChoice {
    F32,
    F64,
}

impl PrecisionChoice {
    fn lib(self) -> squall::sim::Precision {
        match self {
            Self::F32 => squall::sim::Precision::F32,
            Self::F64 => squall::sim::Precision::F64,
        }
    }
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
        /// Precision of the batched kernels (default f64 on the CPU, f32 on the GPU).
        #[arg(long, value_enum)]
        precision: Option<PrecisionChoice>,
        /// Override the number of samples.
        #[arg(long)]
        samples: Option<usize>,
        /// Override the seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Output folder (default out/<study name>). squall writes a new folder or replaces
        /// one it wrote itself; anything else is refused before the run.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Allow writing into an existing empty folder.
        #[arg(long)]
        force: bool,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Validate a study and print the plan size, memory and a time estimate.
    Check {
        /// Study file (TOML).
        study: PathBuf,
        /// Override the number of samples.
        #[arg(long)]
        samples: Option<usize>,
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
        /// Backend: the CPU kernel, or the GPU kernel (with the CPU kernel and the naive
        /// baseline on the same systems in the same run).
        #[arg(long, value_enum, default_value = "cpu")]
        backend: BenchBackend,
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
    /// Closed-loop throughput of a study's Affine controllers on a backend, the scalar
    /// reference beside it (prints JSON lines).
    Loop {
        /// Study file (TOML).
        study: PathBuf,
        /// Backend measured.
        #[arg(long, value_enum, default_value = "auto")]
        backend: BackendChoice,
        /// Precision (default: f64 and f32).
        #[arg(long, value_enum)]
        precision: Option<PrecisionChoice>,
        /// Samples (default: the study's).
        #[arg(long)]
        samples: Option<usize>,
        /// Timed repetitions (the fastest is reported).
        #[arg(long, default_value_t = 3)]
        repeats: usize,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Closed-loop QP-in-the-loop throughput of a study's MPC controllers, with the samples'
    /// warm starts and without (every constrained step to Clarabel) (prints JSON lines).
    Qp {
        /// Study file (TOML).
        study: PathBuf,
        /// Samples to run.
        #[arg(long, default_value_t = 64)]
        samples: usize,
    },
    /// Explicit-MPC evaluations per second of a study's explicit partitions: the CPU twin on
    /// one thread and on all cores, the GPU kernel in f32 and f64, same points (prints JSON
    /// lines). Under `CI` the points shrink to a smoke size.
    Explicit {
        /// Study file (TOML) with `explicit = { … }` on a constrained MPC controller.
        study: PathBuf,
        /// θ points evaluated.
        #[arg(long, default_value_t = 100_000)]
        points: usize,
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
        let style = ProgressStyle::with_template(
            "{prefix:>10} [{bar:30}] {pos}/{len} {elapsed_precise} (eta {eta_precise})",
        )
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

/// Peak resident memory of this process (Linux: VmHWM), in bytes.
fn peak_memory_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    proc_kib(&status, "VmHWM:")
}

/// The machine's memory (Linux: MemTotal), in bytes.
fn machine_memory_bytes() -> Option<u64> {
    proc_kib(&std::fs::read_to_string("/proc/meminfo").ok()?, "MemTotal:")
}

fn proc_kib(text: &str, key: &str) -> Option<u64> {
    let line = text.lines().find(|l| l.starts_with(key))?;
    let kib: u64 = line[key.len()..].trim().trim_end_matches("kB").trim().parse().ok()?;
    Some(kib * 1024)
}

/// A probability with enough digits to be read at any sample count.
fn prob(p: f64) -> String {
    if p == 0.0 || !(0.0..1e-3).contains(&p) { format!("{p:.4}") } else { format!("{p:.3e}") }
}

fn hours_minutes(s: f64) -> String {
    let m = (s / 60.0).round() as u64;
    format!("{}:{:02}", m / 60, m % 60)
}

fn mib(b: u64) -> String {
    format!("{:.1} MiB", b as f64 / (1u64 << 20) as f64)
}

struct RunArgs {
    opts: RunOptions,
    out: Option<PathBuf>,
    force: bool,
    threads: Option<usize>,
}

fn cmd_run(study_path: &Path, args: RunArgs) -> anyhow::Result<u8> {
    let start = Instant::now();
    let threads = threads_pool(args.threads)?;
    let text =
        std::fs::read(study_path).with_context(|| format!("reading {}", study_path.display()))?;
    let study = Arc::new(load(study_path)?);
    // Where the outputs go is settled before anything runs: a refused or unwritable folder
    // costs no simulation, and nothing is touched.
    let dir = args.out.unwrap_or_else(|| PathBuf::from("out").join(&study.name));
    let cwd = std::env::current_dir().context("current folder")?;
    let staging = squall::report::write::prepare(&dir, &cwd, args.force)?;
    eprintln!("study `{}`: {} threads", study.name, threads);
    let results = run::run(study.clone(), &args.opts, &Bars)?;
    eprintln!("backend: {} ({})", results.backend, results.backend_why);
    for (c, route) in results.controllers.iter().zip(&results.routes) {
        if let Some(why) = &route.unsupported {
            eprintln!("  {} runs on {}: {}", c.name, route.backend, why);
        }
    }
    let mut files = squall::report::render_all(&results);
    let provenance = Provenance {
        git_revision: option_env!("SQUALL_GIT_REVISION").map(String::from),
        study_hash: fnv1a64(&text),
        study_path: study_path.display().to_string(),
        threads,
        wall_s: start.elapsed().as_secs_f64(),
        command: std::env::args().collect::<Vec<_>>().join(" "),
        peak_memory_bytes: peak_memory_bytes(),
    };
    squall::report::add_run_json(&mut files, &results, &provenance);
    staging.commit(&files)?;
    for c in &results.controllers {
        let st = &c.stability;
        let modes: Vec<String> =
            st.by_status.iter().map(|s| format!("{} {}", s.status.as_str(), s.count)).collect();
        // Draws of several runs (a grid, several scenarios): the trials are the draws.
        let trials = if st.runs == st.samples {
            st.samples.to_string()
        } else {
            format!("{} draws ({} runs)", st.samples, st.runs)
        };
        eprintln!(
            "  {:<16} failures {}/{}  (p_fail {}, 95% CI [{}, {}])  {}",
            c.name,
            st.failures,
            trials,
            prob(st.p_fail),
            prob(st.ci95.0),
            prob(st.ci95.1),
            modes.join(", ")
        );
    }
    if results.study.failures_custom {
        let set: Vec<&str> = results.study.failures.iter().map(|s| s.as_str()).collect();
        eprintln!("  (failures as chosen by the study: {})", set.join(", "));
    }
    for c in &results.claims {
        eprintln!("  claim {}: {}", if c.holds { "holds" } else { "does NOT hold" }, c.check.text);
    }
    for c in &results.criteria {
        eprintln!(
            "  criterion {}: {} (measured {}, needs {} {})",
            if c.holds { "passes" } else { "FAILED" },
            c.check.text,
            squall::report::markdown::with_unit(c.measured, &c.check.unit),
            c.check.op.symbol(),
            squall::report::markdown::threshold(&c.check)
        );
    }
    eprintln!(
        "wrote {} ({} files) in {:.2} s{}",
        dir.display(),
        files.len(),
        start.elapsed().as_secs_f64(),
        provenance.peak_memory_bytes.map_or(String::new(), |b| format!(", peak memory {}", mib(b)))
    );
    Ok(if results.criteria_met() { 0 } else { 1 })
}

fn cmd_check(path: &Path, samples: Option<usize>) -> anyhow::Result<u8> {
    let study = std::sync::Arc::new(load(path)?);
    if samples == Some(0) {
        anyhow::bail!("--samples must be at least 1");
    }
    let opts = RunOptions { samples, ..RunOptions::default() };
    let size = run::plan_size(&study, &opts);
    let designs = run::design_nominal(&study)?;
    let sample_steps = (size.samples * size.controllers * size.steps) as f64;
    println!("study `{}` is valid", study.name);
    println!(
        "plan: {} draws × {} grid cells = {} parameter samples × {} scenarios = {} samples, × {} controllers, {} steps each ({:.3e} sample-steps)",
        size.draws,
        size.parameter_samples / size.draws,
        size.parameter_samples,
        size.scenarios,
        size.samples,
        size.controllers,
        size.steps,
        sample_steps
    );
    let memory = run::memory::estimate(&study, &size, &designs)?;
    let items: Vec<String> = memory
        .items
        .iter()
        .filter(|(_, b)| *b > 0)
        .map(|(n, b)| format!("{n} {}", mib(*b)))
        .collect();
    println!("memory: about {} held at the peak ({})", mib(memory.total()), items.join(", "));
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
    let estimate = run::estimate_time(&study, &opts)?;
    let seconds = estimate.seconds();
    let threads = |n: usize| if n == 1 { "one thread".to_string() } else { format!("{n} threads") };
    println!(
        "time estimate: {:.1} s ({} h:mm) on {}: simulate {:.1} s ({:.3e} sample-steps/s on {}, measured on a pilot of {} of {} draws), other stages {:.1} s (the pilot's)",
        seconds,
        hours_minutes(seconds),
        threads(estimate.threads),
        estimate.simulate_s,
        estimate.rate,
        threads(estimate.pilot_threads),
        estimate.pilot_draws,
        estimate.draws,
        estimate.other_s,
    );
    if seconds > 3600.0 {
        println!("warning: the run would take about {} h:mm", hours_minutes(seconds));
    }
    if let Some(total) = machine_memory_bytes()
        && memory.total() > total
    {
        println!(
            "warning: the run would need about {} but this machine has {}",
            mib(memory.total()),
            mib(total)
        );
    }
    Ok(0)
}

fn cmd_bench(which: BenchCommand) -> anyhow::Result<u8> {
    match which {
        BenchCommand::Lti { backend, states, samples, steps, precision, seed, threads } => {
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
            match backend {
                BenchBackend::Cpu => println!("{}", squall::bench::run_lti_bench(&cfg)),
                BenchBackend::Gpu => println!(
                    "{}",
                    squall::bench::run_lti_bench_gpu(&cfg, AdapterPolicy::AllowSoftware)?
                ),
            }
        }
        BenchCommand::Loop { study, backend, precision, samples, repeats, threads } => {
            threads_pool(threads)?;
            let study = Arc::new(load(&study)?);
            let cfg = run::bench::LoopBench {
                samples,
                backend: backend.lib(),
                precisions: precision.map(PrecisionChoice::lib).into_iter().collect(),
                repeats,
            };
            for line in run::bench::bench_loop(study, &cfg)? {
                println!("{line}");
            }
        }
        BenchCommand::Qp { study, samples } => {
            let study = Arc::new(load(&study)?);
            for line in run::bench::bench_qp(study, samples)? {
                println!("{line}");
            }
        }
        BenchCommand::Explicit { study, points } => {
            if points == 0 {
                anyhow::bail!("--points must be positive");
            }
            // CI runs the benchmark as a smoke test of its wiring, not for its numbers.
            let points = if std::env::var_os("CI").is_some() { points.min(2000) } else { points };
            let study = Arc::new(load(&study)?);
            let machine = machine_name();
            for mut line in run::bench::bench_explicit(study, points)? {
                line["machine"] = serde_json::json!(machine);
                println!("{line}");
            }
        }
    }
    Ok(0)
}

/// The CPU model and core count, for benchmark lines (`/proc/cpuinfo` where there is one).
fn machine_name() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo").ok().and_then(|info| {
        info.lines()
            .find(|l| l.starts_with("model name"))
            .and_then(|l| l.split(':').nth(1))
            .map(|m| m.trim().to_string())
    });
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!(
        "{} ({cores} cores, {})",
        model.unwrap_or_else(|| "unknown CPU".into()),
        std::env::consts::ARCH
    )
}

/// `squall backends`: the CPU backend, every wgpu adapter (one line each), and what
/// `--backend auto` would pick and why.
fn cmd_backends() -> anyhow::Result<u8> {
    println!(
        "cpu\tavailable\trayon; f64 reference, batched f32/f64 LTI kernel; Clarabel for QP laws"
    );
    let adapters = enumerate_adapters();
    if adapters.is_empty() {
        println!("gpu\tnone\twgpu found no adapter (no Vulkan/Metal driver)");
    }
    for a in &adapters {
        println!("gpu {}\t{}", a.index, a.describe());
    }
    match choose_adapter(&adapters, AdapterPolicy::HardwareOnly) {
        Ok(c) => println!("auto\tgpu {}: {}", c.index, c.reason),
        Err(e) => println!("auto\tcpu: {e}"),
    }
    match choose_adapter(&adapters, AdapterPolicy::AllowSoftware) {
        Ok(c) => println!("gpu\t--backend gpu uses gpu {}: {}", c.index, c.reason),
        Err(e) => println!("gpu\t--backend gpu fails: {e}"),
    }
    Ok(0)
}

/// Runs the command line; returns the exit code.
pub fn main() -> u8 {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run { study, backend, precision, samples, seed, out, force, threads } => {
            let opts = RunOptions {
                samples,
                seed,
                backend: backend.lib(),
                precision: precision.map(PrecisionChoice::lib),
                ..RunOptions::default()
            };
            cmd_run(&study, RunArgs { opts, out, force, threads })
        }
        Command::Check { study, samples } => cmd_check(&study, samples),
        Command::Backends => cmd_backends(),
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
