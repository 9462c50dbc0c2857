//! The settings of one `lsdppo finetune` run: every flag but `--config`, `--resume` and
//! `--json` is a key of the `--config FILE.toml` file ([`FinetuneSettings`], unknown keys
//! refused by name), flags given on the command line override the file, and what neither
//! gives keeps the defaults listed in `--help`. Also the translation into the trainer's
//! [`FinetuneConfig`] and the checks of the values. Not for running anything.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use serde::Deserialize;
use train::finetune::{FinetuneConfig, RewardMode, TrainScope};
use train::sdp::SdliConfig;

use super::FinetuneArgs;

/// The fine-tuning method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// DPPO over the denoising chain of the SDP.
    Sdppo,
    /// SDPPO plus state-dependent latency injection.
    LSdppo,
    /// The DPPO baseline: the same DPPO code on an ANN diffusion checkpoint
    /// (`lsdppo pretrain --kind ann`).
    Dppo,
}

impl Method {
    /// The name used in run folders and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::Sdppo => "sdppo",
            Self::LSdppo => "l-sdppo",
            Self::Dppo => "dppo",
        }
    }
}

/// Which weights PPO moves (`--train-scope`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ValueEnum, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scope {
    /// Every layer of the trainable copy.
    #[default]
    All,
    /// The decoder only.
    Decoder,
}

/// The fine-tuning reward (`--reward`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ValueEnum, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RewardArg {
    /// The environment's staged reward.
    #[default]
    Env,
    /// 1 per step in success.
    Success,
}

/// Every setting of a fine-tuning run; the field names are the keys of the config file and,
/// with `-` for `_`, the flags. Paths are relative to the working directory, as on the
/// command line.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FinetuneSettings {
    /// Pretraining checkpoint (required).
    pub ckpt: Option<PathBuf>,
    /// Method (required).
    pub method: Option<Method>,
    /// Run directory (required).
    pub out: Option<PathBuf>,
    /// PPO iterations.
    pub iterations: u32,
    /// Parallel environments.
    pub envs: usize,
    /// Episode length override (control steps).
    pub max_episode_steps: Option<usize>,
    /// Seed.
    pub seed: u64,
    /// Weight c_b of the BC term.
    pub bc_coef: f32,
    /// Demonstrations for the BC term and the SDLI adaptation.
    pub demos: Option<PathBuf>,
    /// Multiplier of the clip schedule.
    pub clip_scale: f32,
    /// Actor learning rate.
    pub actor_lr: f32,
    /// Critic learning rate.
    pub critic_lr: f32,
    /// Update epochs per iteration.
    pub update_epochs: usize,
    /// Minibatch size.
    pub minibatch: usize,
    /// Critic-only iterations first.
    pub critic_warmup: u32,
    /// Weight c_e of the entropy term.
    pub ent_coef: f32,
    /// SDLI warm-up in iterations (none: a quarter of the iterations).
    pub psi_warmup: Option<u32>,
    /// SDLI final gate strength.
    pub psi_max: f32,
    /// Inverted SDLI gate.
    pub sdli_inverted: bool,
    /// SDLI adaptation epochs before PPO.
    pub sdli_adapt_epochs: usize,
    /// SDLI adaptation learning rate.
    pub sdli_adapt_lr: f32,
    /// Which actor weights PPO moves.
    pub train_scope: Scope,
    /// The reward PPO maximises.
    pub reward: RewardArg,
    /// Validation period in iterations (0: never).
    pub eval_every: u32,
    /// Validation episodes.
    pub eval_episodes: usize,
    /// Base seed of the validation episodes.
    pub eval_seed: u64,
    /// Wall-clock limit of one invocation, minutes.
    pub max_minutes: Option<f64>,
}

impl Default for FinetuneSettings {
    fn default() -> Self {
        Self {
            ckpt: None,
            method: None,
            out: None,
            iterations: 20,
            envs: 8,
            max_episode_steps: None,
            seed: 0,
            bc_coef: 0.0,
            demos: None,
            clip_scale: 1.0,
            actor_lr: 1e-4,
            critic_lr: 1e-3,
            update_epochs: 10,
            minibatch: 500,
            critic_warmup: 2,
            ent_coef: 0.0,
            psi_warmup: None,
            psi_max: 0.2,
            sdli_inverted: false,
            sdli_adapt_epochs: 0,
            sdli_adapt_lr: 1e-4,
            train_scope: Scope::All,
            reward: RewardArg::Env,
            eval_every: 0,
            eval_episodes: 50,
            eval_seed: 1000,
            max_minutes: None,
        }
    }
}

/// A run's settings with the required ones present.
#[derive(Debug, Clone, PartialEq)]
pub struct FinetuneRun {
    /// Pretraining checkpoint.
    pub ckpt: PathBuf,
    /// Method.
    pub method: Method,
    /// Run directory.
    pub out: PathBuf,
    /// Everything else.
    pub s: FinetuneSettings,
}

impl FinetuneSettings {
    /// Reads a config file (every key optional, unknown keys refused).
    pub fn from_file(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))
    }

    /// The file of `--config` (or the defaults) with every flag given on the command line
    /// laid over it.
    pub fn of_args(args: &FinetuneArgs) -> Result<Self> {
        let mut s = match &args.config {
            Some(p) => Self::from_file(p)?,
            None => Self::default(),
        };
        macro_rules! set {
            ($($f:ident),* ; $($o:ident),*) => {
                $(if let Some(v) = &args.$f { s.$f = v.clone(); })*
                $(if let Some(v) = &args.$o { s.$o = Some(v.clone()); })*
            };
        }
        set!(iterations, envs, seed, bc_coef, clip_scale, actor_lr, critic_lr, update_epochs,
             minibatch, critic_warmup, ent_coef, psi_max, sdli_adapt_epochs, sdli_adapt_lr,
             train_scope, reward, eval_every, eval_episodes, eval_seed;
             ckpt, method, out, max_episode_steps, demos, psi_warmup, max_minutes);
        s.sdli_inverted |= args.sdli_inverted;
        Ok(s)
    }

    /// The run, once `ckpt`, `method` and `out` are known and every value passes its check.
    pub fn into_run(self) -> Result<FinetuneRun> {
        let (Some(ckpt), Some(method), Some(out)) =
            (self.ckpt.clone(), self.method, self.out.clone())
        else {
            bail!("--ckpt, --method and --out are needed (as flags or config keys)");
        };
        self.check()?;
        Ok(FinetuneRun {
            ckpt,
            method,
            out,
            s: self,
        })
    }

    fn check(&self) -> Result<()> {
        if self.envs == 0 {
            bail!("--envs must be at least 1");
        }
        if self.bc_coef != 0.0 && self.demos.is_none() {
            bail!("--bc-coef needs --demos (the BC term trains on them)");
        }
        self.finetune_config(1).validate()?;
        self.sdli_config().validate()?;
        train::run::Budget::new(self.max_minutes)?;
        Ok(())
    }

    /// The trainer's configuration for `steps_per_iter` chunk steps per iteration.
    pub fn finetune_config(&self, steps_per_iter: usize) -> FinetuneConfig {
        FinetuneConfig {
            iterations: self.iterations,
            steps_per_iter,
            seed: self.seed,
            bc_coef: self.bc_coef,
            ent_coef: self.ent_coef,
            clip_scale: self.clip_scale,
            actor_lr: self.actor_lr,
            critic_lr: self.critic_lr,
            update_epochs: self.update_epochs,
            minibatch: self.minibatch,
            critic_warmup_iters: self.critic_warmup,
            reward: match self.reward {
                RewardArg::Env => RewardMode::Env,
                RewardArg::Success => RewardMode::Success,
            },
            scope: match self.train_scope {
                Scope::All => TrainScope::All,
                Scope::Decoder => TrainScope::Decoder,
            },
            ..Default::default()
        }
    }

    /// The SDLI configuration of an L-SDPPO run.
    pub fn sdli_config(&self) -> SdliConfig {
        SdliConfig {
            warmup_iters: self.psi_warmup.unwrap_or((self.iterations / 4).max(1)),
            psi_max: self.psi_max,
            inverted: self.sdli_inverted,
            ..Default::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    use crate::cli::{Cli, Command};

    /// `lsdppo finetune <flags>` as the command line parses it.
    fn parse(flags: &[&str]) -> FinetuneArgs {
        let argv = ["lsdppo", "finetune"].iter().chain(flags);
        match Cli::try_parse_from(argv).expect("parses").command {
            Some(Command::Finetune(a)) => a,
            other => panic!("not finetune: {other:?}"),
        }
    }

    fn temp_file(name: &str, text: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!("lsdppo-cfg-{}-{name}", std::process::id()));
        std::fs::write(&p, text).expect("write config");
        p
    }

    #[test]
    fn without_flags_or_file_the_defaults_are_the_documented_ones() {
        let s = FinetuneSettings::of_args(&parse(&[])).expect("settings");
        assert_eq!(s, FinetuneSettings::default());
        let (i, e, u, m, w) = (
            s.iterations,
            s.envs,
            s.update_epochs,
            s.minibatch,
            s.critic_warmup,
        );
        assert_eq!((i, e, u, m, w), (20, 8, 10, 500, 2));
        assert_eq!((s.actor_lr, s.critic_lr, s.clip_scale), (1e-4, 1e-3, 1.0));
        assert_eq!((s.psi_max, s.sdli_adapt_lr), (0.2, 1e-4));
        assert_eq!((s.eval_every, s.eval_episodes, s.eval_seed), (0, 50, 1000));
        assert_eq!((s.train_scope, s.reward), (Scope::All, RewardArg::Env));
        assert!(s.max_minutes.is_none() && s.psi_warmup.is_none() && s.demos.is_none());
        // The trainer's own defaults fill what the command does not set.
        let c = s.finetune_config(25);
        let d = FinetuneConfig::default();
        assert_eq!(
            (c.gamma, c.lambda, c.vf_coef, c.target_kl),
            (d.gamma, d.lambda, d.vf_coef, d.target_kl)
        );
    }

    #[test]
    fn a_config_file_gives_the_run_its_flags_give_and_a_flag_overrides_it() {
        let flags = [
            "--ckpt",
            "a/pretrain.ckpt",
            "--method",
            "l-sdppo",
            "--out",
            "runs/x",
            "--iterations",
            "150",
            "--envs",
            "32",
            "--max-minutes",
            "20",
            "--train-scope",
            "decoder",
            "--actor-lr",
            "1e-4",
            "--clip-scale",
            "1",
            "--minibatch",
            "10000",
            "--eval-every",
            "8",
            "--bc-coef",
            "0.5",
            "--demos",
            "data/cap.demos",
            "--sdli-adapt-epochs",
            "20",
            "--psi-warmup",
            "0",
            "--sdli-inverted",
            "--reward",
            "success",
            "--max-episode-steps",
            "40",
            "--seed",
            "3",
        ];
        let file = temp_file(
            "same.toml",
            r#"
ckpt = "a/pretrain.ckpt"
method = "l-sdppo"
out = "runs/x"
iterations = 150
envs = 32
max_minutes = 20
train_scope = "decoder"
actor_lr = 1e-4
clip_scale = 1
minibatch = 10000
eval_every = 8
bc_coef = 0.5
demos = "data/cap.demos"
sdli_adapt_epochs = 20
psi_warmup = 0
sdli_inverted = true
reward = "success"
max_episode_steps = 40
seed = 3
"#,
        );
        let by_flags = FinetuneSettings::of_args(&parse(&flags)).expect("flags");
        let cfg = file.display().to_string();
        let by_file = FinetuneSettings::of_args(&parse(&["--config", &cfg])).expect("file");
        assert_eq!(by_file, by_flags);
        let (a, b) = (
            by_file.into_run().expect("run"),
            by_flags.into_run().expect("run"),
        );
        assert_eq!(a, b);
        assert_eq!(a.s.finetune_config(13), b.s.finetune_config(13));
        assert_eq!(a.s.sdli_config(), b.s.sdli_config());
        // A flag given on the command line wins over the file; the rest stays the file's.
        let over = FinetuneSettings::of_args(&parse(&[
            "--config",
            &cfg,
            "--actor-lr",
            "3e-4",
            "--method",
            "sdppo",
        ]))
        .expect("override");
        assert_eq!((over.actor_lr, over.method), (3e-4, Some(Method::Sdppo)));
        assert_eq!((over.iterations, over.minibatch), (150, 10000));
        let _ = std::fs::remove_file(&file);
    }

    #[test]
    fn an_unknown_key_is_refused_by_name_and_required_settings_are_asked_for() {
        let file = temp_file("bad.toml", "actor_lr = 1e-4\nactor_rate = 3\n");
        let err = FinetuneSettings::from_file(&file).expect_err("unknown key");
        assert!(format!("{err:#}").contains("actor_rate"), "{err:#}");
        let _ = std::fs::remove_file(&file);
        let err = FinetuneSettings::default().into_run().expect_err("no ckpt");
        assert!(format!("{err:#}").contains("--ckpt"), "{err:#}");
        // Values are checked by the trainer's own validation.
        let mut s = FinetuneSettings {
            ckpt: Some("c".into()),
            method: Some(Method::Sdppo),
            out: Some("o".into()),
            ..Default::default()
        };
        s.clip_scale = 0.0;
        let err = s.clone().into_run().expect_err("clip");
        assert!(format!("{err:#}").contains("clip_scale"), "{err:#}");
        (s.clip_scale, s.psi_max) = (1.0, 1.5);
        let err = s.clone().into_run().expect_err("psi");
        assert!(format!("{err:#}").contains("psi_max"), "{err:#}");
        (s.psi_max, s.bc_coef) = (0.2, 0.5);
        let err = s.into_run().expect_err("bc without demos");
        assert!(format!("{err:#}").contains("--demos"), "{err:#}");
    }

    /// Every file in configs/ parses with the parser of the command it is for, so a stale
    /// key fails here: pretraining files (`[net]`/`[train]` tables), the PPO baselines'
    /// (`ppo*.toml`, `gppo*.toml`) and fine-tuning (all others).
    #[test]
    fn every_committed_config_parses() {
        #[derive(Debug, Deserialize)]
        #[serde(deny_unknown_fields)]
        #[allow(dead_code)]
        struct Pretrain {
            net: Option<train::sdp::SdpConfig>,
            train: Option<train::pretrain::PretrainConfig>,
        }
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
        let mut seen = 0;
        for entry in std::fs::read_dir(&dir).expect("configs/") {
            let path = entry.expect("entry").path();
            if path.extension().is_none_or(|e| e != "toml") {
                continue;
            }
            let name = path
                .file_name()
                .and_then(|n| n.to_str())
                .unwrap_or("")
                .to_owned();
            let text = std::fs::read_to_string(&path).expect("read");
            let tables = text.lines().any(|l| l.starts_with('['));
            let parsed = if tables {
                toml::from_str::<Pretrain>(&text)
                    .map(|_| ())
                    .map_err(anyhow::Error::from)
            } else if name.starts_with("ppo") || name.starts_with("gppo") {
                crate::baseline_cmd::PpoSettings::from_file(&path).map(|_| ())
            } else {
                // Values checked as a run would (the per-task paths come from flags).
                FinetuneSettings::from_file(&path).and_then(|s| {
                    FinetuneSettings {
                        demos: Some("data/task.demos".into()),
                        ..s
                    }
                    .check()
                })
            };
            if let Err(e) = parsed {
                panic!("{name}: {e:#}");
            }
            seen += 1;
        }
        assert!(seen >= 6, "only {seen} configs found in {}", dir.display());
    }
}
