//! One module per subcommand.

pub mod baseline;
pub mod bench;
pub mod bench_ipc;
pub mod client;
pub mod demo;
pub mod learn;
pub mod mrac;
pub mod run;
pub mod sim;
pub mod single;
pub mod train;

use crate::cli::{BaselineCommand, BenchCommand, Command, EvalCommand, PolicyCommand, SimCommand};
use crate::config::AucConfig;

/// Runs `command`.
///
/// # Errors
/// Whatever the subcommand reports.
pub fn dispatch(
    command: Command,
    config: &AucConfig,
    verbose: bool,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    match command {
        Command::Demo { seed } => demo::run(config, seed.unwrap_or(config.seed), out),
        Command::Single(args) => single::run(config, &args, out),
        Command::Run(args) => run::run(config, &args, out),
        Command::Controller(args) => run::node(config, run::NodeRole::Controller, &args),
        Command::Learner(args) => run::node(config, run::NodeRole::Learner, &args),
        Command::User(args) => run::node(config, run::NodeRole::User, &args),
        Command::Runs => crate::registry::print(out),
        Command::Client(args) => {
            use auc_ipc::message::RequestKind;
            match (&args.send, args.pause, args.resume) {
                _ if args.status => client::status(&args.run, out),
                _ if args.web => crate::web::serve(
                    &args.run,
                    &crate::web::Options {
                        listen: args.listen,
                        port: args.port,
                    },
                    out,
                ),
                (Some(text), ..) => client::send(&args.run, text, args.follow, out),
                (None, true, _) => client::request(&args.run, RequestKind::Pause),
                (None, _, true) => client::request(&args.run, RequestKind::Resume),
                (None, false, false) => crate::tui::run(&args.run),
            }
        }
        Command::Sim(SimCommand::Run(args)) => run::node(config, run::NodeRole::Sim, &args),
        Command::Sim(SimCommand::Info { domain }) => sim::info(config, &domain, out),
        Command::Sim(SimCommand::Replay {
            domain,
            state,
            actions,
        }) => sim::replay(config, &domain, &state, &actions, out),
        Command::Bench(BenchCommand::Sim {
            domain,
            steps,
            passes,
            json,
        }) => bench::sim(
            config,
            domain.as_deref(),
            steps,
            passes,
            json.as_deref(),
            out,
        ),
        Command::Bench(BenchCommand::Learner {
            samples,
            iterations,
            seeds,
            first_seed,
            generators,
            out: dir,
        }) => bench::learner(
            config,
            &samples,
            (
                iterations.unwrap_or(config.learner.initial_iterations),
                &seeds,
                first_seed,
            ),
            &generators,
            dir.as_deref(),
            out,
        ),
        Command::Bench(BenchCommand::Sac { obs, act, updates }) => {
            bench::sac(config, obs, act, updates, out)
        }
        Command::Bench(BenchCommand::Baselines {
            domain,
            unsup_steps,
            rounds,
            per_round,
            json,
        }) => baseline::bench(
            config,
            &domain,
            unsup_steps,
            rounds,
            per_round,
            json.as_deref(),
            out,
        ),
        Command::Bench(BenchCommand::Reward {
            dim,
            steps,
            pairs,
            epochs,
            json,
        }) => baseline::bench_reward((dim, steps, pairs), epochs, json.as_deref(), out),
        Command::Bench(BenchCommand::Ipc { round_trips, json }) => {
            bench_ipc::run(round_trips, json.as_deref(), out)
        }
        Command::Bench(BenchCommand::IpcEcho { run, socket }) => bench_ipc::echo(&run, &socket),
        Command::Bench(BenchCommand::Pipeline {
            domain,
            episodes,
            passes,
            json,
            browser,
        }) => bench_ipc::pipeline(
            config,
            (&domain, episodes, passes),
            (json.as_deref(), browser),
            out,
        ),
        Command::Learn(args) => learn::run(config, &args, out),
        Command::Mrac(args) => mrac::run(&args, out),
        Command::Baseline(BaselineCommand::Train(args)) => baseline::train(config, &args, out),
        Command::Baseline(BaselineCommand::Export { run, out: dir }) => {
            baseline::export(&run, &dir, out)
        }
        Command::Eval(EvalCommand::Table51(args)) => {
            eval_table(config, crate::evaluation::TableId::T51, args, out)
        }
        Command::Eval(EvalCommand::Table52(args)) => {
            eval_table(config, crate::evaluation::TableId::T52, args, out)
        }
        Command::Eval(EvalCommand::Merge { dirs, out: dir }) => {
            crate::evaluation::merge(&dirs, &dir, out)
        }
        Command::Eval(EvalCommand::StaysDown {
            from,
            out: dir,
            after,
            method,
            domains,
            policies,
        }) => crate::evaluation::stays_down::run(
            &crate::evaluation::stays_down::Request {
                from,
                out: dir,
                after,
                method,
                domains: domains
                    .iter()
                    .map(|d| d.parse())
                    .collect::<Result<Vec<auc_sim::Domain>, _>>()?,
                policies,
            },
            out,
        ),
        Command::Eval(EvalCommand::WhileLearning {
            from,
            out: dir,
            method,
            policies,
        }) => crate::evaluation::while_learning::run((&from, &dir), method, &policies, out),
        Command::Eval(EvalCommand::Cell {
            out: dir,
            method,
            domain,
            user,
            policies,
            initial,
        }) => crate::evaluation::run_cell(
            config,
            &crate::evaluation::CellRequest {
                out: dir,
                method,
                domain,
                user,
                inputs: crate::evaluation::Inputs { policies, initial },
            },
        ),
        Command::Train {
            domain,
            steps,
            out: dir,
            checkpoint_every,
        } => train::run(config, &domain, steps, &dir, checkpoint_every, out),
        Command::Policy(PolicyCommand::Eval {
            domain,
            checkpoint,
            command_profile,
            episodes,
            json,
        }) => train::eval(
            config,
            &train::EvalArgs {
                domain: &domain,
                checkpoint: &checkpoint,
                profile: command_profile.as_deref(),
                episodes,
                json: json.as_deref(),
                verbose,
            },
            out,
        ),
        Command::Policy(PolicyCommand::Export {
            checkpoint,
            out: dir,
        }) => train::export(&checkpoint, &dir, out),
        Command::Config => {
            write!(out, "{}", config.to_toml()?)?;
            Ok(())
        }
    }
}

/// `auc eval table-…`: the request from the arguments.
fn eval_table(
    config: &AucConfig,
    table: crate::evaluation::TableId,
    args: crate::cli::EvalArgs,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    use crate::evaluation::{Identity, Inputs, Request, parse_shard};
    let methods = match args.methods.is_empty() {
        true => table.methods().to_vec(),
        false => args.methods,
    };
    let domains = match args.domains.is_empty() {
        true => auc_sim::Domain::ALL.to_vec(),
        false => args
            .domains
            .iter()
            .map(|d| d.parse())
            .collect::<Result<Vec<auc_sim::Domain>, _>>()?,
    };
    let request = Request {
        identity: Identity {
            table,
            budget: args.budget,
            seed: args.seed,
            users: args.users,
        },
        methods,
        domains,
        out: args.out.unwrap_or_else(|| {
            std::path::PathBuf::from(format!("runs/eval-{}-{}", table.stem(), args.budget.name()))
        }),
        jobs: args
            .jobs
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from)),
        shard: args.shard.as_deref().map(parse_shard).transpose()?,
        inputs: Inputs {
            policies: args.policies,
            initial: args.initial,
        },
    };
    crate::evaluation::run(config, &request, out)
}
