//! `ddpg-agent`: learns a fast-charging policy from a `battery-sim serve` plant over gRPC.

mod baselines;
mod cli;
mod config;
mod ddpg;
mod experiment;
mod kernels;
mod lifetime;
mod plant;
mod plots;
mod run;
mod study;

use anyhow::Result;
use clap::Parser;
use cli::{Cli, Command};
use plant::reconnect::RetryPolicy;
use study::plan::{run_single_trial, run_study, StudyPlan};

/// mimalloc for Rust's allocations; its "override" feature also takes libtorch's malloc.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    // First, before any tensor op: a run's numbers must not depend on the CPU's kernels.
    if let Err(e) = kernels::pin() {
        eprintln!("ddpg-agent: warning: {e}; this run's numbers may differ on another CPU");
    }
    tch::set_num_threads(1);
    let cli = Cli::parse();
    let runtime = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    match runtime.block_on(run(cli.command)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // No libtorch backtrace reaches a user, whichever path its error took.
            eprintln!("error: {}", ddpg::files::torch_message(&format!("{e:#}")));
            std::process::ExitCode::FAILURE
        }
    }
}

/// Hands each command over to the library, with its settings taken from the flags.
async fn run(command: Command) -> Result<()> {
    match command {
        Command::Train {
            flags,
            init_from,
            resume,
            reconnect_first_delay_s,
            reconnect_max_delay_s,
            reconnect_budget_s,
            out,
        } => {
            let retry = RetryPolicy {
                first_delay_s: reconnect_first_delay_s,
                max_delay_s: reconnect_max_delay_s,
                budget_s: reconnect_budget_s,
            };
            let (cfg, paths) = flags.train_run(out, init_from, resume, retry)?;
            let summary = experiment::train_and_report(&cfg, &paths).await?;
            println!("{}", serde_json::to_string(&summary)?);
        }
        Command::Eval {
            flags,
            checkpoint,
            v0,
            t0_k,
            ambient_k,
            out,
        } => {
            let source = run::source::Source::checkpoint(&checkpoint)?;
            let cfg = flags.config_for(&source)?;
            let start = cli::eval_start(&cfg, v0, t0_k, ambient_k)?;
            let server = flags.server()?;
            let line = experiment::eval_beside_governor(
                &cfg,
                &server,
                &source.actor,
                &start,
                out.as_deref(),
            )
            .await?;
            println!("{line}");
        }
        Command::Baseline { which, flags } => {
            let cfg = flags.config()?;
            let line = experiment::validation_baseline(&cfg, &flags.server()?, which).await?;
            println!("{line}");
        }
        Command::Plot { runs, out } => plots::runs_png(&runs, &out)?,
        Command::Experiment {
            flags,
            seeds,
            aged_episodes,
            jobs,
            scenarios,
            scenario_seeds,
            out,
        } => {
            let base = flags.config()?;
            anyhow::ensure!(seeds >= 1 && jobs >= 1, "--seeds and --jobs must be >= 1");
            let plan = StudyPlan::new(base, seeds, aged_episodes, jobs, scenarios, scenario_seeds);
            let server = flags.server()?;
            // The trials run on threads of their own, each with its own runtime.
            tokio::task::spawn_blocking(move || run_study(&plan, &server, &out)).await??;
        }
        Command::Trial {
            flags,
            aged_episodes,
            scenario,
            out,
        } => {
            let plan = StudyPlan::single_trial(flags.config()?, aged_episodes, scenario);
            let server = flags.server()?;
            let done = tokio::task::spawn_blocking(move || {
                run_single_trial(&plan, &server, &out, scenario)
            })
            .await??;
            println!("{}", serde_json::to_string(&done)?);
        }
        Command::Lifetime {
            flags,
            cycles,
            ambient_k,
            seeds,
            weights,
            test_cells,
            cccv_c_rates,
            plating_margins_v,
            jobs,
            out,
        } => {
            let plan = lifetime::LifetimePlan {
                base: cli::lifetime_base(flags.config()?),
                cycles,
                ambients_k: ambient_k,
                seeds,
                weights,
                cells: test_cells,
                jobs,
                cccv_c_rates,
                plating_margins_v,
            };
            plan.validate()?;
            let server = flags.server()?;
            tokio::task::spawn_blocking(move || lifetime::run_lifetime(&plan, &server, &out))
                .await??;
        }
        Command::Report { dir } => match dir.join(lifetime::table::LIFETIME_FILE).is_file() {
            true => lifetime::report::write_report(&dir)?,
            false => study::report::write_report(&dir)?,
        },
    }
    Ok(())
}
