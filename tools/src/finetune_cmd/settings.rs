//! The settings of one `lsdppo finetune` run: every flag but `--config`, `--resume` and
//! `--json` is a key of the `--config FILE.toml` file ([`FinetuneSettings`], unknown keys
//! refused by name), flags given on the command line override the file, and what neither
//! gives keeps the defaults listed in `--help`. Also the translation into the trainer's
//! [`FinetuneConfig`] and the checks of the values. Not for running anything.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use serde::Deserialize;
use serde::de::DeserializeOwned;
use train::dppo::{FinetuneConfig, TrainScope};
use train::rl::RewardMode;
use train::sdp::SdliConfig;

use super::FinetuneArgs;

/// A TOML settings file (unknown keys refused by the settings type).
pub(crate) fn read_toml<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))
}

/// The settings of the `--config` file, or the defaults without one.
pub(crate) fn config_or_default<T: DeserializeOwned + Default>(path: Option<&Path>) -> Result<T> {
    path.map_or_else(|| Ok(T::default()), read_toml)
}

/// Lays the flags given on the command line over settings `s` from `args` (fields of the
/// same names): `lay_flags!(s, args; plain, fields; optional, fields)` — a plain setting
/// takes the flag's value, an optional one `Some` of it; a flag not given leaves it.
macro_rules! lay_flags {
    ($s:ident, $args:ident; $($f:ident),* ; $($o:ident),*) => {
        $(if let Some(v) = &$args.$f { $s.$f = v.clone(); })*
        $(if let Some(v) = &$args.$o { $s.$o = Some(v.clone()); })*
    };
}
pub(crate) use lay_flags;

/// Default std floor of the fine-tuned steps while training: 0.03, not DPPO's 0.1
/// ([`train::dppo::MIN_STD`], `configs/paper-finetune.toml`), at which the rollouts of the
/// H 512 cap SDP succeeded in 0.13–0.34 instead of 0.50–0.81 (docs/RESULTS.md).
pub(crate) const DEFAULT_MIN_STD: f32 = 0.03;
/// Default c_b of the BC term when demonstrations are given.
pub(crate) const DEFAULT_BC_COEF: f32 = 0.5;
/// Default SDLI adaptation epochs of an l-sdppo run with demonstrations.
pub(crate) const DEFAULT_ADAPT_EPOCHS: usize = 20;

/// Most parallel environments a fine-tuning run may ask for.
pub(crate) const MAX_ENVS: usize = 1024;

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
    /// Weight c_b of the BC term (none: 0.5 with `demos`, 0 without; see
    /// [`FinetuneSettings::bc`]).
    pub bc_coef: Option<f32>,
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
    /// Early-stop threshold of the approximate KL per actor minibatch (none: off).
    pub target_kl: Option<f32>,
    /// Discount of the advantages and returns.
    pub gamma: f32,
    /// GAE λ of the advantages.
    pub gae_lambda: f32,
    /// Weight c_e of the entropy term.
    pub ent_coef: f32,
    /// Std floor of the fine-tuned denoising steps while training.
    pub min_std: f32,
    /// SDLI warm-up in iterations (none: 0 after an SDLI adaptation, else a quarter of the
    /// iterations).
    pub psi_warmup: Option<u32>,
    /// SDLI final gate strength.
    pub psi_max: f32,
    /// Inverted SDLI gate.
    pub sdli_inverted: bool,
    /// SDLI adaptation epochs before PPO (none: 20 for l-sdppo with `demos`, else 0; see
    /// [`FinetuneSettings::adapt_epochs`]).
    pub sdli_adapt_epochs: Option<usize>,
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
    /// Keep every validated policy as its own blob.
    pub keep_validated: bool,
    /// Decay of the running average of the actor weights kept beside the run (none: no
    /// average).
    pub actor_ema: Option<f32>,
    /// Wall-clock limit of one invocation, minutes.
    pub max_minutes: Option<f64>,
}

impl Default for FinetuneSettings {
    fn default() -> Self {
        Self {
            ckpt: None,
            method: None,
            out: None,
            iterations: 40,
            envs: 32,
            max_episode_steps: None,
            seed: 0,
            bc_coef: None,
            demos: None,
            clip_scale: 10.0,
            actor_lr: 3e-4,
            critic_lr: 1e-3,
            update_epochs: 10,
            minibatch: 10_000,
            critic_warmup: 2,
            target_kl: None,
            gamma: FinetuneConfig::default().gamma,
            gae_lambda: FinetuneConfig::default().lambda,
            ent_coef: 0.0,
            min_std: DEFAULT_MIN_STD,
            psi_warmup: None,
            psi_max: 0.2,
            sdli_inverted: false,
            sdli_adapt_epochs: None,
            sdli_adapt_lr: 1e-4,
            train_scope: Scope::Decoder,
            reward: RewardArg::Env,
            eval_every: 8,
            eval_episodes: 50,
            eval_seed: 1000,
            keep_validated: false,
            actor_ema: None,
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
        read_toml(path)
    }

    /// The file of `--config` (or the defaults) with every flag given on the command line
    /// laid over it.
    pub fn of_args(args: &FinetuneArgs) -> Result<Self> {
        let mut s: Self = config_or_default(args.config.as_deref())?;
        lay_flags!(s, args;
            iterations, envs, seed, clip_scale, actor_lr, critic_lr, update_epochs,
            minibatch, critic_warmup, gamma, gae_lambda, ent_coef, min_std, psi_max, sdli_adapt_lr,
            train_scope, reward, eval_every, eval_episodes, eval_seed;
            ckpt, method, out, max_episode_steps, demos, psi_warmup, max_minutes, bc_coef,
            sdli_adapt_epochs, actor_ema, target_kl);
        s.sdli_inverted |= args.sdli_inverted;
        s.keep_validated |= args.keep_validated;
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
        // Bounds checked before anything is allocated (each env is a physics world of
        // a few MB; 100,000 of them aborted the process).
        if !(1..=MAX_ENVS).contains(&self.envs) {
            bail!("--envs must be between 1 and {MAX_ENVS}");
        }
        if self.iterations == 0 && self.adapt_epochs() == 0 {
            bail!(
                "--iterations must be at least 1 (0 only with --sdli-adapt-epochs: adapt, save the state, stop)"
            );
        }
        if self.max_episode_steps == Some(0) {
            bail!("--max-episode-steps must be at least 1");
        }
        if self.eval_every > 0
            && !(1..=train::eval::MAX_EVAL_EPISODES).contains(&self.eval_episodes)
        {
            bail!(
                "--eval-episodes must be between 1 and {} when validating",
                train::eval::MAX_EVAL_EPISODES
            );
        }
        if let Some(d) = self.actor_ema
            && !(d > 0.0 && d < 1.0)
        {
            bail!("--actor-ema must be in (0, 1), not {d}");
        }
        if self.bc() != 0.0 && self.demos.is_none() {
            bail!("--bc-coef needs --demos (the BC term trains on them)");
        }
        self.finetune_config(1).validate()?;
        self.sdli_config().validate()?;
        train::run::Budget::new(self.max_minutes)?;
        Ok(())
    }

    /// Weight c_b of the BC term: as set, else 0.5 when demonstrations are given (the
    /// setting of the fine-tuning that lifted success, docs/RESULTS.md) and 0 without.
    pub fn bc(&self) -> f32 {
        self.bc_coef.unwrap_or(if self.demos.is_some() {
            DEFAULT_BC_COEF
        } else {
            0.0
        })
    }

    /// SDLI adaptation epochs: as set, else 20 for l-sdppo with demonstrations (without it
    /// the pretrained SDPs lost most of their success under the gate, docs/RESULTS.md) and
    /// 0 otherwise.
    pub fn adapt_epochs(&self) -> usize {
        self.sdli_adapt_epochs.unwrap_or(
            if self.method == Some(Method::LSdppo) && self.demos.is_some() {
                DEFAULT_ADAPT_EPOCHS
            } else {
                0
            },
        )
    }

    /// The trainer's configuration for `steps_per_iter` chunk steps per iteration.
    pub fn finetune_config(&self, steps_per_iter: usize) -> FinetuneConfig {
        FinetuneConfig {
            iterations: self.iterations,
            steps_per_iter,
            seed: self.seed,
            bc_coef: self.bc(),
            ent_coef: self.ent_coef,
            min_std: self.min_std,
            clip_scale: self.clip_scale,
            actor_lr: self.actor_lr,
            critic_lr: self.critic_lr,
            update_epochs: self.update_epochs,
            minibatch: self.minibatch,
            critic_warmup_iters: self.critic_warmup,
            target_kl: self
                .target_kl
                .unwrap_or(FinetuneConfig::default().target_kl),
            gamma: self.gamma,
            lambda: self.gae_lambda,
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
            warmup_iters: self.psi_warmup.unwrap_or(if self.adapt_epochs() > 0 {
                0
            } else {
                (self.iterations / 4).max(1)
            }),
            psi_max: self.psi_max,
            inverted: self.sdli_inverted,
            ..Default::default()
        }
    }
}

#[cfg(test)]
mod tests;
