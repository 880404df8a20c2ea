//! `coi`: the one command of a coi deployment.
//!
//! A thin CLI: `coi run` is `coi_runtime::run`, every other command but `train` and
//! `instruct` is an experiment of `coi_experiments`.

mod train;

use std::ffi::OsString;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use coi_dataset::{DriftConfig, Split, Variant};
use coi_experiments::{bench, collect, data, eval, expert_table, report};
use coi_runtime::{session, task};

/// Chain-of-Imagination agents as separate processes over iceoryx2 shared memory.
#[derive(Debug, Parser)]
#[command(version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run a task file: start env-bridge, policy-proc and imaginator-proc, publish the
    /// instruction schedule, supervise, write results.
    Run {
        /// The task file (TOML).
        task: PathBuf,
        /// Parent folder of the run folder.
        #[arg(long, default_value = "runs")]
        out: PathBuf,
        /// iceoryx2 deployment name (default: unique per run).
        #[arg(long)]
        deployment: Option<String>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Throughput and latency figures on this machine (prints, asserts nothing).
    Bench {
        /// Raw Crafter steps.
        #[arg(long, default_value_t = 3000)]
        raw_steps: u64,
        /// Steps per pipeline episode.
        #[arg(long, default_value_t = 1000)]
        pipeline_steps: u32,
        /// Frames per transport measurement.
        #[arg(long, default_value_t = 2000)]
        frames: u64,
        /// Only these sections (repeatable; default: all).
        #[arg(long, value_enum)]
        only: Vec<bench::Section>,
    },
    /// The scripted expert's success table through the real runtime (instruction × seed).
    ExpertTable {
        /// Seeds (one episode each).
        #[arg(long, default_value_t = 10)]
        seeds: u64,
        /// First seed.
        #[arg(long, default_value_t = 1000)]
        first_seed: u64,
        /// Steps per episode.
        #[arg(long, default_value_t = 300)]
        steps: u32,
    },
    /// The receiving side of a transport measurement (started by `coi bench`).
    #[command(hide = true)]
    BenchPeer {
        #[arg(long, value_enum)]
        transport: bench::Transport,
        #[arg(long)]
        deployment: String,
        #[arg(long)]
        bytes: usize,
        #[arg(long)]
        count: u64,
        #[arg(long)]
        socket: PathBuf,
    },
    /// Record expert play for training (resumable: run it again to continue).
    Collect {
        /// Dataset folder (default: `$COI_CACHE/play`, see `coi_dataset::cache_root`).
        #[arg(long, default_value_os_t = coi_dataset::default_play_root())]
        out: PathBuf,
        /// A TOML file of collection settings (fields of the collection config; see
        /// docs/data.md); flags below override it.
        #[arg(long)]
        config: Option<PathBuf>,
        /// At least this many frames.
        #[arg(long)]
        frames: Option<u64>,
        /// At least this many world seeds (one episode each).
        #[arg(long)]
        min_seeds: Option<u64>,
        /// Steps per episode.
        #[arg(long)]
        episode_length: Option<u32>,
        /// Episodes per block (one session).
        #[arg(long)]
        block_episodes: Option<u64>,
        /// Master seed.
        #[arg(long)]
        master_seed: Option<u64>,
        /// Share of perturbed steps.
        #[arg(long)]
        perturb: Option<f64>,
        /// Sessions in parallel (default: one per core).
        #[arg(long)]
        jobs: Option<usize>,
    },
    /// Goal Drift Collection: index events and build the triplets of every variant.
    Drift {
        /// Dataset folder (default: `$COI_CACHE/play`, see `coi_dataset::cache_root`).
        #[arg(long, default_value_os_t = coi_dataset::default_play_root())]
        data: PathBuf,
        /// Smallest drift (steps).
        #[arg(long, default_value_t = DriftConfig::default().k_min)]
        k_min: u32,
        /// Largest drift (steps).
        #[arg(long, default_value_t = DriftConfig::default().k_max)]
        k_max: u32,
        /// Backward drifts per event.
        #[arg(long, default_value_t = DriftConfig::default().backward)]
        backward: u32,
        /// Drift of the fixed-timestep ablation.
        #[arg(long, default_value_t = DriftConfig::default().fixed_k)]
        fixed_k: u32,
        /// Seed of the k draws.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Threads (default: one per core).
        #[arg(long)]
        jobs: Option<usize>,
    },
    /// Train a model (PyTorch, in the project venv); arguments after the model go to the
    /// trainer (see `coi train <model> -- --help`).
    Train {
        /// Which model.
        #[arg(value_enum)]
        model: train::Model,
        /// Passed to the trainer.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// The whole evaluation in one report (tasks, chains, held-out phrasings, asynchrony,
    /// faults, one GIF per method): writes report.md and its figures (resumable: run it again
    /// to continue) and publishes them into docs/results.
    Report {
        /// Few seeds and short episodes, in CI-sized time (published as report-quick.md).
        #[arg(long)]
        quick: bool,
        /// Where the runs go (default: `$COI_CACHE/report` or `…/report-quick`).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Sessions in parallel (default: one per core).
        #[arg(long)]
        jobs: Option<usize>,
        /// Folder of the learned weights.
        #[arg(long, default_value = "models/weights")]
        weights_dir: PathBuf,
        /// Where to publish the report and its figures.
        #[arg(long, default_value = "docs/results")]
        publish: PathBuf,
        /// Do not publish (the report stays in `--out`).
        #[arg(long)]
        no_publish: bool,
        /// Only these parts (repeatable; default: all): a partial report stays in `--out`.
        #[arg(long, value_enum)]
        only: Vec<report::Part>,
    },
    /// The programmatic evaluation: tasks × methods × seeds through the runtime; writes
    /// eval.json, eval.md and eval.png (resumable: run it again to continue).
    Eval {
        /// Output folder.
        #[arg(long, default_value = "runs/eval")]
        out: PathBuf,
        /// Tasks (default: all).
        #[arg(long, value_enum, value_delimiter = ',')]
        tasks: Vec<eval::EvalTask>,
        /// Methods (default: all).
        #[arg(long, value_enum, value_delimiter = ',')]
        methods: Vec<eval::Method>,
        /// Seeds per task and method.
        #[arg(long, default_value_t = 20)]
        seeds: u64,
        /// First seed (in the evaluation range).
        #[arg(long, default_value_t = 0)]
        first_seed: u64,
        /// Steps per episode.
        #[arg(long, default_value_t = 1000)]
        steps: u32,
        /// A new goal every k frames.
        #[arg(long, default_value_t = eval::EVERY)]
        every: u64,
        /// The oracle's k: a new look-ahead goal every k frames, k steps ahead (chosen on
        /// training seeds, `models/weights/policy_net.md`).
        #[arg(long, default_value_t = eval::ORACLE_EVERY)]
        oracle_every: u64,
        /// The `coi` Imaginator's k, both goal paths (chosen on training seeds,
        /// `docs/results/goal_interval.md`).
        #[arg(long, default_value_t = eval::COI_EVERY)]
        coi_every: u64,
        /// PolicyNet classifier-free guidance scale.
        #[arg(long, default_value_t = coi_protocol::config::DEFAULT_GUIDANCE)]
        guidance: f64,
        /// Sessions in parallel (default: one per core).
        #[arg(long)]
        jobs: Option<usize>,
        /// Folder of the learned weights.
        #[arg(long, default_value = "models/weights")]
        weights_dir: PathBuf,
        /// Draw frames with Crafter's own render (the same frames, slower; to time it).
        #[arg(long)]
        crafter_render: bool,
        /// Asynchronous goals: the policy acts on the newest goal and never waits for one (the
        /// deployment's way; in lockstep the env then outruns a slow imaginator, and goals grow
        /// old with the machine's load). Default: synchronous, each goal made from the frame
        /// it starts at (the paper's Algorithm 2).
        #[arg(long)]
        asynchronous: bool,
    },
    /// DAgger rollouts: the PolicyNet (with oracle goals, and with none) on training-only
    /// world seeds through the runtime, the scripted expert's action recorded at every state
    /// it visits; the table is the closed-loop units on those seeds (resumable).
    Dagger {
        /// Output folder (one per round), e.g. $COI_CACHE/dagger/round-1.
        #[arg(long)]
        out: PathBuf,
        /// Folder of the weights that act (the round's PolicyNet).
        #[arg(long, default_value = "models/weights")]
        weights_dir: PathBuf,
        /// Tasks (default: all).
        #[arg(long, value_enum, value_delimiter = ',')]
        tasks: Vec<eval::EvalTask>,
        /// Methods (default: oracle and unconditional, the two the policy is trained for).
        #[arg(long, value_enum, value_delimiter = ',')]
        methods: Vec<eval::Method>,
        /// Seeds per task and method.
        #[arg(long, default_value_t = 8)]
        seeds: u64,
        /// Index of the first seed within the DAgger range.
        #[arg(long, default_value_t = 0)]
        offset: u64,
        /// Steps per episode.
        #[arg(long, default_value_t = 500)]
        steps: u32,
        /// A new goal every k frames (and the oracle's look-ahead).
        #[arg(long, default_value_t = 10)]
        every: u64,
        /// The oracle's own k, where it differs from `--every`.
        #[arg(long)]
        oracle_every: Option<u64>,
        /// PolicyNet classifier-free guidance scale.
        #[arg(long, default_value_t = coi_protocol::config::DEFAULT_GUIDANCE)]
        guidance: f64,
        /// Where the policy would step onto lava, execute the expert's label instead (the
        /// state is labelled either way; the rollout goes on past the mistake).
        #[arg(long)]
        guard_lava: bool,
        /// Synchronous goals, as `coi eval` gives them: to choose on training seeds what the
        /// evaluation then runs (an Imaginator's k, its goal path). Default: asynchronous, as
        /// the DAgger rounds' rollouts ran, so they stay reproducible.
        #[arg(long)]
        synchronous: bool,
        /// Sessions in parallel (default: one per core).
        #[arg(long)]
        jobs: Option<usize>,
    },
    /// Look at a dataset.
    Data {
        #[command(subcommand)]
        command: DataCommand,
    },
    /// Publish one instruction into a running deployment.
    Instruct {
        /// Deployment name.
        #[arg(long)]
        deployment: String,
        /// Instruction id (must increase over the run).
        #[arg(long, default_value_t = 1_000_000)]
        id: u32,
        /// The text (1..=256 bytes of UTF-8).
        text: OsString,
    },
    /// A live view of a running deployment in the browser (frames, the imagination in force and
    /// its source frame, instruction, goal age, rates, restarts); read-only.
    Watch {
        /// Deployment name (`coi run --deployment`, or the one a run prints).
        deployment: String,
        /// Address to serve the page on.
        #[arg(long, default_value = "127.0.0.1:8088")]
        addr: std::net::SocketAddr,
    },
    /// Remove what a deployment left in shared memory once none of its processes is alive (a
    /// remote host's deployment: `coi run` calls it there after a run).
    Release {
        /// Deployment name.
        deployment: String,
    },
}

#[derive(Debug, Subcommand)]
enum DataCommand {
    /// Frames, episodes, events per kind, triplets per variant, k distribution, disk size.
    Stats {
        /// Dataset folder (default: `$COI_CACHE/play`, see `coi_dataset::cache_root`).
        #[arg(long, default_value_os_t = coi_dataset::default_play_root())]
        data: PathBuf,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// A contact sheet of random triplets (observation | sub-goal, instruction, k) as PNG.
    Sheet {
        /// Dataset folder (default: `$COI_CACHE/play`, see `coi_dataset::cache_root`).
        #[arg(long, default_value_os_t = coi_dataset::default_play_root())]
        data: PathBuf,
        /// Triplets on the sheet.
        #[arg(long, default_value_t = 24)]
        count: usize,
        /// goal_drift, backward_only, forward_only or backward_once_fixed.
        #[arg(long, default_value = "goal_drift")]
        variant: String,
        /// train, validation or test.
        #[arg(long, default_value = "train")]
        split: String,
        /// Seed of the draw.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output file (default: <data>/sheets/<variant>-<split>-seed<seed>.png).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, usize::from)
}

fn main() -> ExitCode {
    coi_protocol::exit::init_logging();
    match run(Cli::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("coi: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Removes what killed `coi` processes left in shared memory, and says so.
fn sweep_stale() -> anyhow::Result<()> {
    let (swept, alive) =
        coi_protocol::sweep_stale_deployments().context("removing stale deployments")?;
    for s in swept {
        eprintln!(
            "coi: removed stale deployment {} ({} files; its supervisor was gone)",
            s.name, s.files
        );
    }
    for s in alive {
        eprintln!(
            "coi: stale deployment {} still has {} live nodes; left alone",
            s.name, s.nodes
        );
    }
    Ok(())
}

fn bin_dir() -> anyhow::Result<PathBuf> {
    std::env::current_exe()
        .context("locating the coi binary")?
        .parent()
        .map(PathBuf::from)
        .context("the coi binary has no folder")
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    sweep_stale()?;
    match cli.command {
        Command::Bench {
            raw_steps,
            pipeline_steps,
            frames,
            only,
        } => {
            let config = bench::BenchConfig {
                raw_steps,
                pipeline_steps,
                frames,
            };
            bench::bench(config, &only, &bin_dir()?)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::ExpertTable {
            seeds,
            first_seed,
            steps,
        } => {
            expert_table::expert_table(seeds, first_seed, steps, &bin_dir()?)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Collect {
            out,
            config,
            frames,
            min_seeds,
            episode_length,
            block_episodes,
            master_seed,
            perturb,
            jobs,
        } => {
            let mut cfg = match config {
                Some(path) => {
                    let text = std::fs::read_to_string(&path)
                        .with_context(|| format!("reading {}", path.display()))?;
                    toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?
                }
                None => collect::CollectConfig::default(),
            };
            cfg.frames = frames.unwrap_or(cfg.frames);
            cfg.min_seeds = min_seeds.unwrap_or(cfg.min_seeds);
            cfg.episode_length = episode_length.unwrap_or(cfg.episode_length);
            cfg.block_episodes = block_episodes.unwrap_or(cfg.block_episodes);
            cfg.master_seed = master_seed.unwrap_or(cfg.master_seed);
            cfg.perturb = perturb.unwrap_or(cfg.perturb);
            let summary = collect::collect(&collect::CollectOptions {
                out: out.clone(),
                config: cfg,
                jobs: jobs.unwrap_or_else(cores),
                bin_dir: bin_dir()?,
            })?;
            eprintln!(
                "collect: {} frames, {} episodes ({} died) in {} blocks; this run: {} blocks in {:.0} s, {:.0} frames/s; {:.1} MB in {}",
                summary.frames,
                summary.episodes,
                summary.died,
                summary.blocks,
                summary.blocks_run,
                summary.wall_s,
                summary.frames_per_s,
                summary.disk_bytes as f64 / 1e6,
                out.display()
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Drift {
            data: root,
            k_min,
            k_max,
            backward,
            fixed_k,
            seed,
            jobs,
        } => {
            let cfg = DriftConfig {
                k_min,
                k_max,
                backward,
                fixed_k,
                seed,
            };
            data::drift(&root, &cfg, jobs.unwrap_or_else(cores))?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Train { model, args } => train::train(model, &args),
        Command::Report {
            quick,
            out,
            jobs,
            weights_dir,
            publish,
            no_publish,
            only,
        } => {
            let profile = if quick {
                report::Profile::QUICK
            } else {
                report::Profile::FULL
            };
            let folder = if quick { "report-quick" } else { "report" };
            let out = out.unwrap_or_else(|| coi_dataset::cache_root().join(folder));
            report::report(&report::ReportOptions {
                out: out.clone(),
                profile,
                jobs: jobs.unwrap_or_else(cores),
                bin_dir: bin_dir()?,
                weights_dir,
                publish: (!no_publish && only.is_empty()).then_some(publish),
                only,
            })?;
            eprintln!(
                "report: {} (runs in {})",
                out.join("report.md").display(),
                out.display()
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Eval {
            out,
            tasks,
            methods,
            seeds,
            first_seed,
            steps,
            every,
            oracle_every,
            coi_every,
            guidance,
            jobs,
            weights_dir,
            crafter_render,
            asynchronous,
        } => {
            let config = eval::EvalConfig {
                tasks: or_default(tasks, &eval::EvalTask::ALL),
                methods: or_default(methods, &eval::Method::ALL),
                seeds,
                first_seed,
                steps,
                every,
                oracle_every: Some(oracle_every),
                coi_every: Some(coi_every),
                guidance,
                labels: false,
                guard_lava: false,
                held_out: false,
                synchronous: !asynchronous,
            };
            eval::eval(&eval::EvalOptions {
                out: out.clone(),
                config: config.clone(),
                jobs: jobs.unwrap_or_else(cores),
                bin_dir: bin_dir()?,
                weights_dir,
                render: if crafter_render {
                    coi_protocol::config::Render::Crafter
                } else {
                    coi_protocol::config::Render::Rust
                },
            })?;
            print!("{}", std::fs::read_to_string(out.join("eval.md"))?);
            eprintln!("eval: results in {}", out.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Dagger {
            out,
            weights_dir,
            tasks,
            methods,
            seeds,
            offset,
            steps,
            every,
            oracle_every,
            guidance,
            guard_lava,
            synchronous,
            jobs,
        } => {
            let config = eval::EvalConfig {
                tasks: or_default(tasks, &eval::EvalTask::ALL),
                methods: or_default(
                    methods,
                    &[eval::Method::Oracle, eval::Method::Unconditional],
                ),
                seeds,
                first_seed: coi_dataset::DAGGER_SEEDS.start + offset,
                steps,
                every,
                oracle_every,
                // `--every` is every producer's k here: the selection of `coi`'s k runs this.
                coi_every: None,
                guidance,
                labels: true,
                guard_lava,
                held_out: false,
                synchronous,
            };
            eval::eval(&eval::EvalOptions {
                out: out.clone(),
                config,
                jobs: jobs.unwrap_or_else(cores),
                bin_dir: bin_dir()?,
                weights_dir,
                render: coi_protocol::config::Render::Rust,
            })?;
            print!("{}", std::fs::read_to_string(out.join("eval.md"))?);
            eprintln!(
                "dagger: labelled episodes and their table in {}",
                out.display()
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Data { command } => {
            match command {
                DataCommand::Stats { data: root, json } => {
                    let stats = data::stats(&root)?;
                    if json {
                        println!("{}", serde_json::to_string_pretty(&stats)?);
                    } else {
                        data::print_stats(&stats);
                    }
                }
                DataCommand::Sheet {
                    data: root,
                    count,
                    variant,
                    split,
                    seed,
                    out,
                } => {
                    let variant = Variant::from_name(&variant)
                        .with_context(|| format!("no variant {variant:?}"))?;
                    let split = Split::ALL
                        .into_iter()
                        .find(|s| s.name() == split)
                        .with_context(|| format!("no split {split:?}"))?;
                    let path = data::sheet(&data::SheetOptions {
                        root,
                        count,
                        variant,
                        split,
                        seed,
                        out,
                    })?;
                    eprintln!("sheet: {}", path.display());
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::BenchPeer {
            transport,
            deployment,
            bytes,
            count,
            socket,
        } => {
            bench::peer(transport, &deployment, bytes, count, &socket)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Run {
            task,
            out,
            deployment,
            quiet,
        } => {
            let task = task::TaskFile::load(&task)?;
            let bin_dir = bin_dir()?;
            let deployment = deployment.unwrap_or_else(|| format!("run{}", std::process::id()));
            let report = session::run(&session::RunOptions {
                task,
                out_dir: out,
                deployment,
                bin_dir,
                progress: !quiet,
                run_dir: None,
                frame_counter: None,
                log_episodes: true,
            })?;
            eprintln!(
                "coi: {} episodes in {:.1} s ({:.0} frames/s); results in {}",
                report.episodes.len(),
                report.wall_s,
                report.frames_per_s,
                report.run_dir.join("results").display()
            );
            if !report.leftover_files.is_empty() {
                eprintln!(
                    "coi: warning: shared memory left behind: {:?}",
                    report.leftover_files
                );
            }
            if report.interrupted {
                eprintln!("coi: run interrupted: partial results written");
                return Ok(ExitCode::from(coi_protocol::exit::EXIT_INTERRUPTED));
            }
            if let Some(failure) = report.failure {
                eprintln!("coi: run failed: {failure}");
                return Ok(ExitCode::FAILURE);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Release { deployment } => {
            let released = coi_protocol::Deployment::new(&deployment)
                .and_then(|d| d.release())
                .with_context(|| format!("releasing deployment {deployment:?}"))?;
            if !released {
                anyhow::bail!("deployment {deployment:?} still has live processes");
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Watch { deployment, addr } => {
            coi_runtime::live_view::watch(&deployment, addr).context("coi watch")?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Instruct {
            deployment,
            id,
            text,
        } => {
            use std::os::unix::ffi::OsStrExt;
            let bytes = text.as_bytes();
            coi_protocol::payload::Instruction::validate(bytes)
                .context("refusing the instruction")?;
            let deployment = coi_protocol::Deployment::new(&deployment)?;
            let node = deployment.node(coi_protocol::Role::Probe)?;
            let sender = deployment.sender::<coi_protocol::payload::Instruction>(&node)?;
            let mut sample = sender.loan()?;
            sample
                .payload_mut()
                .fill(id, bytes, coi_protocol::clock::monotonic_ns())
                .context("refusing the instruction")?;
            sender.send(sample)?;
            // Receivers map a publisher's memory when they next receive; stay until they have.
            std::thread::sleep(std::time::Duration::from_millis(500));
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// What was chosen on the command line, or `default` when nothing was.
fn or_default<T: Clone>(chosen: Vec<T>, default: &[T]) -> Vec<T> {
    if chosen.is_empty() {
        default.to_vec()
    } else {
        chosen
    }
}
