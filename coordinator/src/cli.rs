//! Command-line arguments.

use std::path::PathBuf;

use clap::{Parser, Subcommand};

/// Adaptive User Control: partial preferences over plant dynamic parameters, a sparse GPLVM,
/// and adaptive control, on MuJoCo.
#[derive(Debug, Parser)]
#[command(name = "auc", version)]
pub struct Cli {
    /// A TOML configuration (see `auc config` for every field and its default).
    #[arg(long, global = true)]
    pub config: Option<PathBuf>,
    /// Say more: MuJoCo's and iceoryx2's warnings, and per-episode rows in the tables of
    /// `policy eval`.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Runs one drone-swarm episode with the default PDPs and prints a summary.
    Demo {
        /// Seed of the initial state (default: the configuration's seed).
        #[arg(long)]
        seed: Option<u64>,
    },
    /// The method end to end in one process: simulator, controller, learner and a simulated
    /// user as pipeline nodes over iceoryx2's in-process service, stepped in turn; writes the
    /// run directory (configuration, feedback log, final reference, results.json).
    Single(RunArgs),
    /// The method end to end as the pipeline: the simulator, controller and learner as child
    /// processes (`auc sim run`, `auc controller`, `auc learner`) plus a simulated user
    /// (`auc user`), over iceoryx2 shared memory; the same run directory as `auc single`, and
    /// for the same seed the same `results.json`.
    Run(RunArgs),
    /// One node of a running pipeline: the controller (started by `auc run`).
    Controller(NodeArgs),
    /// One node of a running pipeline: the learner (started by `auc run`).
    Learner(NodeArgs),
    /// One node of a running pipeline: a simulated user (started by `auc run`).
    User(NodeArgs),
    /// Lists the running pipelines, one per line, the run id first.
    Runs,
    /// A person's preference client on a running pipeline (`auc runs` lists them): the
    /// terminal UI, with `--web` the browser client, or with `--send` one feedback message from
    /// the command line.
    Client(ClientArgs),
    /// Simulator tools.
    #[command(subcommand)]
    Sim(SimCommand),
    /// Benchmarks, side by side with a baseline in the same run.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Fits the GPLVM to partial feedback and prints the predicted PDP trajectory.
    Learn(LearnArgs),
    /// Simulates scalar model reference adaptive control and prints the trajectory as JSON.
    Mrac(MracArgs),
    /// Trains SAC: a PDP-conditioned behaviour policy (DeepMind Control tasks: observation plus
    /// commanded forward velocity, reward = posture × velocity tracking) or the drone-swarm
    /// safety model (actions are PDPs). Resumes from a checkpoint in `--out`.
    Train {
        /// The domain.
        #[arg(long)]
        domain: String,
        /// Environment steps to train to (in all, resumed runs included).
        #[arg(long, default_value_t = 100_000)]
        steps: u64,
        /// Checkpoint folder (`agent.safetensors`, `agent.json`, `config.toml`).
        #[arg(long, default_value = "runs/policy")]
        out: PathBuf,
        /// Checkpoint every this many episodes (and at the end).
        #[arg(long, default_value_t = 10)]
        checkpoint_every: u64,
    },
    /// Trained policies.
    #[command(subcommand)]
    Policy(PolicyCommand),
    /// The preference-based RL baselines (PEBBLE, SURF, Meta-Reward-Net) taught by B-Pref's
    /// scripted teacher, judging the return biased toward a simulated user.
    #[command(subcommand)]
    Baseline(BaselineCommand),
    /// The thesis's evaluation: Table 5.1 (feedback needed to reach the user's target, AUC
    /// against PEBBLE, SURF, MRN and SAC on the biased return) and Table 5.2 (AUC judging
    /// episodes against segments of the initial behaviour), every cell deterministic,
    /// resumable, parallel and sliceable.
    #[command(subcommand)]
    Eval(EvalCommand),
    /// Prints the effective configuration as TOML.
    Config,
}

/// `auc eval ...`.
#[derive(Debug, Subcommand)]
pub enum EvalCommand {
    /// Table 5.1: every (method, domain, user) run, then `table-5-1.{json,md,csv}`, the plots
    /// and `report.md` in `--out` (an evaluation started again on the same folder resumes).
    #[command(name = "table-5-1")]
    Table51(EvalArgs),
    /// Table 5.2: AUC's feedback needed when its user judges each episode, and when it is
    /// shown random segments of the initial behaviour instead.
    #[command(name = "table-5-2")]
    Table52(EvalArgs),
    /// Joins the slices of one evaluation (`--shard I/N` runs) into `--out`, then writes its
    /// tables there.
    Merge {
        /// The slices' folders.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Where to join them.
        #[arg(long)]
        out: PathBuf,
    },
    /// Flies a finished evaluation's AUC users again, on past the point where they reached
    /// the target, and measures how far the error climbs back (`stays-down.{json,md}` in
    /// `--out`; resumes where it stopped).
    #[command(name = "stays-down")]
    StaysDown {
        /// The finished evaluation (its configuration, calibration and budgets are used).
        #[arg(long)]
        from: PathBuf,
        /// Where the runs and the summary go.
        #[arg(long)]
        out: PathBuf,
        /// Episodes flown after the reached rule's third evaluation.
        #[arg(long, default_value_t = 10)]
        after: usize,
        /// auc or auc-safety.
        #[arg(long, value_enum, default_value_t = crate::evaluation::MethodId::Auc)]
        method: crate::evaluation::MethodId,
        /// The columns (default: every domain the evaluation calibrated).
        #[arg(long, value_delimiter = ',')]
        domains: Vec<String>,
        /// Where the DMC tasks' behaviour policies are.
        #[arg(long, default_value = "policies")]
        policies: PathBuf,
    },
    /// Flies the default PDPs over the same episodes as each of a finished evaluation's swarm
    /// runs of one AUC row and sets their colliding pair-steps beside the run's
    /// (`while-learning.{json,md}` in `--out`).
    #[command(name = "while-learning")]
    WhileLearning {
        /// The finished evaluation.
        #[arg(long)]
        from: PathBuf,
        /// Where the summary goes.
        #[arg(long)]
        out: PathBuf,
        /// The row.
        #[arg(long, value_enum, default_value_t = crate::evaluation::MethodId::Auc)]
        method: crate::evaluation::MethodId,
        /// Where the DMC tasks' behaviour policies are.
        #[arg(long, default_value = "policies")]
        policies: PathBuf,
    },
    /// One cell of an evaluation (started by `auc eval table-…`).
    #[command(hide = true)]
    Cell {
        /// The evaluation's folder.
        #[arg(long)]
        out: PathBuf,
        /// The row.
        #[arg(long)]
        method: crate::evaluation::MethodId,
        /// The column.
        #[arg(long)]
        domain: String,
        /// The user's seed.
        #[arg(long)]
        user: u64,
        /// Where the DMC tasks' behaviour policies are.
        #[arg(long)]
        policies: PathBuf,
        /// Where the DMC baselines' initial policies are.
        #[arg(long)]
        initial: PathBuf,
    },
}

/// `auc eval table-…`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Users per method and domain (default: the budget's).
    #[arg(long)]
    pub users: Option<usize>,
    /// The first candidate user's seed (the users are this seed and the next ones, a candidate
    /// already within the tolerance replaced by the next).
    #[arg(long, default_value_t = 1000)]
    pub seed: u64,
    /// quick (CI's minutes), standard (the committed results) or full (the thesis's scale).
    #[arg(long, value_enum, default_value_t = crate::evaluation::Budget::Quick)]
    pub budget: crate::evaluation::Budget,
    /// The evaluation's folder (default `runs/eval-<table>-<budget>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The rows to run (default: the table's all).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub methods: Vec<crate::evaluation::MethodId>,
    /// The columns to run (default: drone-swarm, walker-walk, cheetah-run, quadruped-walk).
    #[arg(long, value_delimiter = ',')]
    pub domains: Vec<String>,
    /// Cells run at once, each a process (default: the machine's cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Run only the slice I of N (every N-th cell from the I-th); join the slices with
    /// `auc eval merge`.
    #[arg(long)]
    pub shard: Option<String>,
    /// Where the DMC tasks' behaviour policies are.
    #[arg(long, default_value = "policies")]
    pub policies: PathBuf,
    /// Where the DMC baselines' initial policies are (`<DIR>/<domain>/agent`).
    #[arg(long, default_value = "policies/initial")]
    pub initial: PathBuf,
}

/// `auc baseline ...`.
#[derive(Debug, Subcommand)]
pub enum BaselineCommand {
    /// Trains one baseline (resumes from a checkpoint in `--out`); prints a progress line per
    /// episode and writes `summary.json` (queries used, PDP error against queries) at the end.
    Train(Box<BaselineArgs>),
    /// Writes the agent of a finished run's checkpoint, without its replay buffer, into
    /// `--out/agent` (with the run's `run.json` and `summary.json`): a DMC baseline's initial
    /// policy for `auc eval` (`policies/initial/<domain>`).
    Export {
        /// The run's folder (`auc baseline train --out`).
        #[arg(long)]
        run: PathBuf,
        /// Where to write it.
        #[arg(long)]
        out: PathBuf,
    },
}

/// `auc baseline train`.
#[derive(Debug, clap::Args)]
pub struct BaselineArgs {
    /// pebble, surf or mrn; or sac, the reference: SAC on the task reward, no teacher.
    #[arg(long)]
    pub method: auc_baselines::Method,
    /// The domain: drone-swarm, walker-walk, cheetah-run or quadruped-walk.
    #[arg(long)]
    pub domain: String,
    /// The simulated user's seed (their target PDP trajectory).
    #[arg(long, default_value_t = 0)]
    pub user: u64,
    /// Seed of the agent, the reward model, the teacher and the episodes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Queries the run may ask in all.
    #[arg(long, default_value_t = 100)]
    pub feedback_budget: u64,
    /// Queries per feedback round (default: the `--settings` file's, or a tenth of the budget).
    #[arg(long)]
    pub per_round: Option<usize>,
    /// Steps per judged segment (default 50 for the DMC tasks, as B-Pref; 10 for the drone
    /// swarm, whose episodes are 60 PDP steps at most).
    #[arg(long)]
    pub segment: Option<usize>,
    /// Environment steps between feedback rounds (default 20 000).
    #[arg(long)]
    pub interact: Option<u64>,
    /// Environment steps to train to (in all, resumed runs included).
    #[arg(long, default_value_t = 100_000)]
    pub steps: u64,
    /// Steps of random actions at the start (default 1000; 0 with `--init`).
    #[arg(long)]
    pub seed_steps: Option<u64>,
    /// Steps of state-entropy pre-training before the first query (default 9000; with
    /// `--init`, steps of the agent's behaviour collected before it, default one episode).
    #[arg(long)]
    pub unsup_steps: Option<u64>,
    /// The teacher: oracle, mistake, noisy, skip, myopic or equal (B-Pref's six; default
    /// oracle, or the `--settings` file's).
    #[arg(long)]
    pub teacher: Option<String>,
    /// Judge the task reward alone (the unbiased teacher that trains a DMC baseline's
    /// initial policy).
    #[arg(long)]
    pub unbiased: bool,
    /// A JSON file of further settings (the `config.json` a run writes shows every one: the
    /// reward model, SURF's and MRN's knobs, SAC, the teacher's irrationalities); those left
    /// out keep their defaults; the flags given take precedence over it (the method, seed and
    /// budget always come from the flags).
    #[arg(long)]
    pub settings: Option<PathBuf>,
    /// Start from the agent of another run's folder (its initial policy), fine-tuning it.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Run folder (`run.json`, `config.json`, `checkpoint/`, `summary.json`, `timing.json`).
    #[arg(long, default_value = "runs/baseline")]
    pub out: PathBuf,
    /// Checkpoint every this many episodes (and at the end).
    #[arg(long, default_value_t = 10)]
    pub checkpoint_every: u64,
    /// Deterministic episodes of the final policy in the summary.
    #[arg(long, default_value_t = 3)]
    pub eval_episodes: u64,
}

/// `auc mrac`: plant `ẏ = −A y + B u`, model `ẏm = −AM ym + BM r`, control `u = φ1 r − φ2 y`,
/// adaptation `φ̇1 = −γ e r sgn(B)`, `φ̇2 = γ e y sgn(B)`, RK4.
#[derive(Debug, clap::Args)]
pub struct MracArgs {
    /// `A,B` of the plant.
    #[arg(long, allow_hyphen_values = true)]
    pub plant: String,
    /// `AM,BM` of the reference model.
    #[arg(long = "reference-model", allow_hyphen_values = true)]
    pub reference_model: String,
    /// Adaptation gain γ.
    #[arg(long)]
    pub gamma: f64,
    /// `square:AMPLITUDE:PERIOD` (starting at +AMPLITUDE at t = 0) or `constant:VALUE`.
    #[arg(long)]
    pub input: String,
    /// Integration step (s).
    #[arg(long, default_value_t = 0.01)]
    pub dt: f64,
    /// End time (s). The trace is held in memory and printed at the end, so `--t-end / --dt`
    /// may be at most 1 000 000 steps.
    #[arg(long = "t-end")]
    pub t_end: f64,
}

/// `auc single` (and, with the pipeline, `auc run`).
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// The domain: drone-swarm, walker-walk, cheetah-run or quadruped-walk.
    #[arg(long, default_value = "drone-swarm")]
    pub domain: String,
    /// Episodes to run.
    #[arg(long, default_value_t = 3)]
    pub episodes: u32,
    /// The run seed: the user, the teacher's draws, the episodes' initial states, the model.
    #[arg(long)]
    pub seed: Option<u64>,
    /// The run directory (created; an existing one is refused, so no run overwrites another).
    /// Default: `runs/<domain>-seed<S>-<k>`, the first `k` not yet taken.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Publish a new reference as soon as each feedback item is fitted, not at episode ends
    /// (for a person watching; the run is then not reproducible to the byte).
    #[arg(long)]
    pub interactive: bool,
    /// Where the DMC tasks' behaviour policies are: `<DIR>/<domain>` (the committed ones by
    /// default, from the repository's root).
    #[arg(long, default_value = "policies")]
    pub policies: PathBuf,
    /// Who gives feedback: `sim`, the seeded simulated user, or `none`, only the people who
    /// attach with `auc client` (the learner then publishes after every item).
    #[arg(long, default_value = "sim", value_parser = ["sim", "none"])]
    pub user: String,
    /// Run the simulation at this many times wall-clock speed (default: 1 with `--user none`,
    /// unpaced otherwise).
    #[arg(long)]
    pub pace: Option<f64>,
}

impl RunArgs {
    /// Whether the seeded simulated user takes part.
    pub fn simulated_user(&self) -> bool {
        self.user == "sim"
    }

    /// The learner publishes after every item: asked for, or no simulated user to say when an
    /// episode's feedback is in.
    pub fn interactive(&self) -> bool {
        self.interactive || !self.simulated_user()
    }

    /// The simulation's pace, if any.
    pub fn pace(&self) -> Option<f64> {
        self.pace
            .or_else(|| (!self.simulated_user()).then_some(1.0))
    }
}

/// `auc client`.
#[derive(Debug, Clone, clap::Args)]
pub struct ClientArgs {
    /// The run id (`auc runs`; `auc run` prints it as it starts).
    #[arg(long)]
    pub run: String,
    /// Send one feedback message and print its acknowledgement, e.g. `t=4.2 T_CA=+ T_OR=-`
    /// (`+` more, `-` less, `=` keep, or a value; `t` defaults to the episode's time now).
    #[arg(long)]
    pub send: Option<String>,
    /// With `--send`: also wait for the next reference and print each named PDP's value at `t`
    /// before and after.
    #[arg(long, requires = "send")]
    pub follow: bool,
    /// Pause the run (the simulator holds) and exit.
    #[arg(long, conflicts_with_all = ["send", "resume"])]
    pub pause: bool,
    /// Resume a paused run and exit.
    #[arg(long, conflicts_with_all = ["send", "pause"])]
    pub resume: bool,
    /// Print the run's episode, step and time now, and exit.
    #[arg(long, conflicts_with_all = ["send", "pause", "resume"])]
    pub status: bool,
    /// The browser client: serve a page (its URL is printed) with the live robot in 3D, each
    /// PDP over the episode and the feedback controls, until the run ends.
    #[arg(long, conflicts_with_all = ["send", "pause", "resume", "status"])]
    pub web: bool,
    /// With `--web`: the port (default: any free one).
    #[arg(long, requires = "web", default_value_t = 0)]
    pub port: u16,
    /// With `--web`: the address to listen on. Only 127.0.0.1 (the default) keeps the page on
    /// this machine; the token in the URL guards it either way.
    #[arg(long, requires = "web", default_value = "127.0.0.1")]
    pub listen: std::net::IpAddr,
}

/// A node of run `--run`.
#[derive(Debug, Clone, clap::Args)]
pub struct NodeArgs {
    /// The run's name (its iceoryx2 prefix).
    #[arg(long)]
    pub run: String,
    /// The domain.
    #[arg(long)]
    pub domain: String,
    /// Where the DMC tasks' behaviour policies are.
    #[arg(long)]
    pub policies: PathBuf,
    /// The run seed.
    #[arg(long)]
    pub seed: u64,
    /// The run directory.
    #[arg(long)]
    pub out: PathBuf,
    /// The learner publishes a reference after every item (the run's `--interactive`).
    #[arg(long)]
    pub interactive: bool,
    /// The simulator's pace (the run's `--pace`).
    #[arg(long)]
    pub pace: Option<f64>,
}

/// `auc learn`.
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("pdps").required(true).args(["domain", "dims"])))]
pub struct LearnArgs {
    /// The domain whose PDPs the feedback names (fixes their number, names and ranges).
    #[arg(long)]
    pub domain: Option<String>,
    /// Serve data of no domain: this many unnamed, unbounded PDPs.
    #[arg(long)]
    pub dims: Option<usize>,
    /// JSON lines, each `{"t": <seconds>, "observed": {"<PDP index>": <value>, ...}}`.
    #[arg(long)]
    pub feedback: PathBuf,
    /// A JSON array of the times (s) to predict at.
    #[arg(long)]
    pub times: PathBuf,
    /// Seed of the fit (default: the configuration's learner seed).
    #[arg(long)]
    pub seed: Option<u64>,
}

/// `auc policy ...`.
#[derive(Debug, Subcommand)]
pub enum PolicyCommand {
    /// A DeepMind Control domain: runs one episode with a behaviour policy following a command
    /// profile and prints the mean absolute velocity-tracking error, beside standing still's
    /// (the mean |command|), the mean command and the mean speed. The drone swarm: flies the
    /// safety model and the default PDPs over the same episodes and prints their collisions,
    /// clearances and progress.
    Eval {
        /// The domain the checkpoint was trained on.
        #[arg(long)]
        domain: String,
        /// The checkpoint folder `auc train` wrote.
        #[arg(long)]
        checkpoint: PathBuf,
        /// JSON `[[t, command], ...]`: piecewise-constant commanded velocity (m/s) from each `t`
        /// (DeepMind Control domains).
        #[arg(long = "command-profile")]
        command_profile: Option<PathBuf>,
        /// Episodes to fly (the drone swarm; seeds 0, 1, ...).
        #[arg(long, default_value_t = 5)]
        episodes: u64,
        /// Also write every figure, per episode too, as JSON to this file.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Writes the deterministic policy of a training checkpoint on its own (`policy.safetensors`
    /// and `policy.json`, a few hundred kB) into `--out`.
    Export {
        /// The checkpoint folder `auc train` wrote.
        #[arg(long)]
        checkpoint: PathBuf,
        /// Where to write the policy.
        #[arg(long)]
        out: PathBuf,
    },
}

/// `auc sim ...`.
#[derive(Debug, Subcommand)]
pub enum SimCommand {
    /// Prints a domain's sizes, PDPs with their ranges, and timing, as JSON.
    Info {
        /// The domain: drone-swarm, walker-walk, cheetah-run or quadruped-walk.
        #[arg(long)]
        domain: String,
    },
    /// One node of a running pipeline: the simulator (started by `auc run`).
    Run(NodeArgs),
    /// Restores a recorded MuJoCo integration state, applies each row of ACTIONS.json for one
    /// control step and prints `{"rewards": [..], "final_qpos": [..], "final_qvel": [..]}`.
    Replay {
        /// The domain.
        #[arg(long)]
        domain: String,
        /// `{"integration_state": [..]}`: `mj_getState(.., mjSTATE_INTEGRATION)` after a reset.
        #[arg(long)]
        state: PathBuf,
        /// A JSON array with one action row per control step.
        #[arg(long)]
        actions: PathBuf,
    },
}

/// `auc bench ...`.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Physics steps per second of `Env::step` next to a bare `mj_step` loop on the same model.
    Sim {
        /// Only this domain (default: all four).
        #[arg(long)]
        domain: Option<String>,
        /// Control steps per timed pass.
        #[arg(long, default_value_t = 3000)]
        steps: usize,
        /// Timed passes per side, alternating; the best is kept.
        #[arg(long, default_value_t = 9)]
        passes: usize,
        /// Also write the results as JSON to this file.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// SAC gradient updates per second (networks 2×256, batch 256 by default) on a replay buffer
    /// of random transitions, for `scripts/bench_sac.py` to set beside Stable-Baselines3.
    Sac {
        /// Observation width (walker-walk's 24 plus one PDP by default).
        #[arg(long, default_value_t = 25)]
        obs: usize,
        /// Action width.
        #[arg(long, default_value_t = 6)]
        act: usize,
        /// Timed updates (after 20 warm-up updates).
        #[arg(long, default_value_t = 500)]
        updates: usize,
    },
    /// Where a PbRL baseline's time goes on a domain (SAC updates, k-NN state entropy, reward
    /// learning, relabelling), with plain SAC's updates in the same run: the pre-training step
    /// (k-NN reward and update) against a plain SAC step, and per feedback round.
    Baselines {
        /// The domain.
        #[arg(long, default_value = "walker-walk")]
        domain: String,
        /// State-entropy pre-training steps (after 1000 random ones; B-Pref's scripts: 9000).
        #[arg(long, default_value_t = 9000)]
        unsup_steps: u64,
        /// Feedback rounds timed after pre-training, 1000 steps apart.
        #[arg(long, default_value_t = 3)]
        rounds: u64,
        /// Queries per round.
        #[arg(long, default_value_t = 50)]
        per_round: usize,
        /// Also write the figures as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// B-Pref's reward ensemble on random labelled pairs: an epoch of PEBBLE's reward learning,
    /// an iteration of SURF's, a relabelling pass; for `scripts/bench_reward.py` to set beside
    /// the same ensemble in PyTorch.
    Reward {
        /// Input features per step (walker-walk's observation, phase and action by default).
        #[arg(long, default_value_t = 31)]
        dim: usize,
        /// Steps per segment.
        #[arg(long, default_value_t = 50)]
        steps: usize,
        /// Labelled pairs.
        #[arg(long, default_value_t = 1000)]
        pairs: usize,
        /// Timed epochs (and SURF iterations), after one untimed.
        #[arg(long, default_value_t = 3)]
        epochs: usize,
        /// Also write the figures as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Round trips SimState → Command between two processes over iceoryx2's shared memory, next
    /// to a Unix-socket ping-pong of the same sizes in the same run: median and 99th percentile.
    Ipc {
        /// Timed round trips per transport (after 200 untimed ones).
        #[arg(long, default_value_t = 5000)]
        round_trips: usize,
        /// Also write the results as JSON to this file.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Control steps per second of `auc run` (a process per node, shared memory) against
    /// `auc single` (one thread) on the same work, alternating passes.
    Pipeline {
        /// The domain.
        #[arg(long, default_value = "drone-swarm")]
        domain: String,
        /// Episodes per pass.
        #[arg(long, default_value_t = 3)]
        episodes: u32,
        /// Passes per mode.
        #[arg(long, default_value_t = 3)]
        passes: usize,
        /// Also write the results as JSON to this file.
        #[arg(long)]
        json: Option<PathBuf>,
        /// A third mode: `auc run` watched by the browser client in a headless Chromium
        /// (`AUC_CHROMIUM` or `chromium`), attached as soon as the run registers.
        #[arg(long)]
        browser: bool,
    },
    /// The far end of `auc bench ipc` (started by it): echoes each state as a command, first
    /// over iceoryx2 in run `--run`, then over the Unix socket `--socket`.
    #[command(hide = true)]
    IpcEcho {
        /// The benchmark's run.
        #[arg(long)]
        run: String,
        /// The socket to connect to.
        #[arg(long)]
        socket: PathBuf,
    },
    /// The GPLVM against our multitask GP (ICM) and independent GPs on synthetic partial
    /// feedback, over several seeds per size: trajectory and hidden-PDP error, coverage of the
    /// 95 % band, fit times, time per SVI iteration and from a new feedback item to an updated
    /// prediction. Writes the data and the results as JSON for `scripts/bench_gplvm.py`, which
    /// runs the GPyTorch peers on the same data.
    Learner {
        /// Feedback sizes `N`, comma-separated.
        #[arg(long, value_delimiter = ',', default_values_t = [40, 200])]
        samples: Vec<usize>,
        /// SVI iterations of each GPLVM fit (default: the learner's `initial_iterations`).
        #[arg(long)]
        iterations: Option<usize>,
        /// Seeds per size (data and fits), comma-separated in the order of `--samples`, or one
        /// count for every size. Ten are too few: over blocks of ten seeds the GPLVM's ratio to
        /// ICM's error ranged 0.70–1.07 at N = 40 and 0.98–1.11 at N = 200.
        #[arg(long, value_delimiter = ',', default_values_t = [30, 20])]
        seeds: Vec<u64>,
        /// The first seed (the tests use seeds below 100).
        #[arg(long, default_value_t = 100)]
        first_seed: u64,
        /// The synthetic tasks, comma-separated (`learner/src/synthetic.rs`): `smooth`, the one
        /// the defaults were first tuned on; `raw`, other frequencies and nonlinearities in raw
        /// units of unequal scales; `bunched`, answers bunched in time and PDPs named rarely.
        #[arg(long, value_delimiter = ',', default_values_t = ["smooth".to_string(), "raw".to_string(), "bunched".to_string()])]
        generators: Vec<String>,
        /// Write `data-<N>-<seed>.json` (`data-<task>-<N>-<seed>.json` but for the smooth task)
        /// and `results.json` into this folder.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}
