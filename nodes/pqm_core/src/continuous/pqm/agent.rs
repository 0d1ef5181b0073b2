//! The continuous PQM as the training loop's [`Agent`] and as a
//! [`ContinuousAgent`] (serving, transfer).

use super::*;

impl ContinuousPqm {
    /// Every network with its checkpoint prefix: what `weights` saves and
    /// `load_weights` restores.
    pub(super) fn nets(&self) -> Vec<(&Mlp, String)> {
        let mut nets = vec![
            (&self.critic, "critic".to_string()),
            (&self.actor, "actor".to_string()),
            (&self.critic_target, "critic_target".to_string()),
            (&self.actor_target, "actor_target".to_string()),
        ];
        nets.extend(
            (0..self.aimers.len()).map(|k| (&self.aimers[k].net, self.aimer_key(k, "aimer"))),
        );
        nets
    }

    /// Aimer `k`'s checkpoint prefix for `what` (`aimer`, `aimer_opt`):
    /// the first aimer's is plain (`aimer`: the layout of the files before
    /// several tasks, which single-task runs keep), the others' carry
    /// their task (`aimer@push`, `aimer_opt@push`).
    fn aimer_key(&self, k: usize, what: &str) -> String {
        match (k, &self.aimers[k].task) {
            (0, _) | (_, None) => what.to_string(),
            (_, Some(task)) => format!("{what}@{task}"),
        }
    }

    /// The goal normalisers with their checkpoint prefixes.
    fn goal_norms(&self) -> impl Iterator<Item = (&Normalizer, &str)> {
        self.goals.iter().map(|g| (&g.norm, g.key.as_str()))
    }
}

/// `(&Mlp, &str)` pairs for [`named_all`] and [`load_all`].
fn borrowed<'a>(nets: &'a [(&'a Mlp, String)]) -> Vec<(&'a Mlp, &'a str)> {
    nets.iter().map(|(n, p)| (*n, p.as_str())).collect()
}

impl ContinuousPqm {
    /// Whether the critic goes on learning on a frozen metric
    /// ([`ContinuousPqmConfig::new_task_critic_lr`]).
    fn critic_learns_on_frozen_metric(&self) -> bool {
        self.config.new_task_critic_lr > 0.0
    }

    /// Polyak update of the critic's and the actor's target networks.
    pub fn update_targets(&mut self) -> Result<()> {
        self.critic_target
            .polyak_from(&self.critic, self.config.polyak)?;
        self.actor_target
            .polyak_from(&self.actor, self.config.polyak)?;
        Ok(())
    }
}

impl Agent for ContinuousPqm {
    type Action = Vec<f32>;

    fn act(&self, task: usize, states: &[f32], goals: &[f32]) -> Result<Vec<Vec<f32>>> {
        Ok(action_rows(
            &self.act_task(task, states, goals)?,
            self.action_dim,
        ))
    }

    fn observe(&mut self, task: usize, episode: &Episode) -> Result<()> {
        if self.metric_frozen {
            return self.observe_goals(task, episode);
        }
        self.check_task(task)?;
        self.observe_task(task, episode);
        Ok(())
    }

    fn train_step(
        &mut self,
        task: usize,
        buffer: &ReplayBuffer,
        rng: &mut ChaCha8Rng,
    ) -> Result<StepLosses> {
        if self.metric_frozen {
            self.check_task(task)?;
            let value = if self.critic_learns_on_frozen_metric() {
                self.critic_step(task, buffer, rng, false)?.loss
            } else {
                0.0
            };
            let aimer = self.aimer_step(task, buffer, rng)?;
            return Ok(StepLosses {
                value,
                aimer,
                ..StepLosses::default()
            });
        }
        self.train_task_step(task, buffer, rng)
    }

    /// The critic's and actor's targets follow once per cycle (on a frozen
    /// metric the critic's alone, when it learns).
    fn end_cycle(&mut self) -> Result<()> {
        if self.metric_frozen {
            if self.critic_learns_on_frozen_metric() {
                self.critic_target
                    .polyak_from(&self.critic, self.config.polyak)?;
            }
            return Ok(());
        }
        self.update_targets()
    }

    fn weights(&self) -> Result<Vec<(String, Tensor)>> {
        let mut out = named_all(&borrowed(&self.nets()));
        if let Some(task) = &self.aimers[0].task {
            out.extend(self.aimers[0].net.named_tensors(&aimer_prefix(task)));
        }
        out.extend(normalizer_tensors(&self.state_norm, "state_norm")?);
        for (norm, key) in self.goal_norms() {
            out.extend(normalizer_tensors(norm, key)?);
        }
        Ok(out)
    }

    fn optimizer_state(&self) -> Result<Vec<(String, Tensor)>> {
        let mut out = self.critic_opt.named_tensors("critic_opt")?;
        out.extend(self.actor_opt.named_tensors("actor_opt")?);
        for (k, a) in self.aimers.iter().enumerate() {
            out.extend(a.opt.named_tensors(&self.aimer_key(k, "aimer_opt"))?);
        }
        Ok(out)
    }

    fn load_optimizer_state(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError> {
        self.critic_opt.load_named(map, "critic_opt")?;
        self.actor_opt.load_named(map, "actor_opt")?;
        for k in 0..self.aimers.len() {
            let key = self.aimer_key(k, "aimer_opt");
            self.aimers[k].opt.load_named(map, &key)?;
        }
        Ok(())
    }

    fn load_weights(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError> {
        let mut state_norm = self.state_norm.clone();
        load_normalizer(map, "state_norm", &mut state_norm)?;
        let mut goal_norms = Vec::with_capacity(self.goals.len());
        for (norm, key) in self.goal_norms() {
            let mut norm = norm.clone();
            load_normalizer(map, key, &mut norm)?;
            goal_norms.push(norm);
        }
        load_all(map, &borrowed(&self.nets()))?;
        self.state_norm = state_norm;
        for (g, norm) in self.goals.iter_mut().zip(goal_norms) {
            g.norm = norm;
        }
        Ok(())
    }
}

impl ContinuousAgent for ContinuousPqm {
    fn aim(&self, states: &[f32], goals: &[f32]) -> Result<Option<Vec<f32>>> {
        Ok(Some(ContinuousPqm::aim(self, states, goals)?))
    }

    fn estimate(&self, states: &[f32], targets: &[f32]) -> Result<Option<Vec<f32>>> {
        Ok(Some(ContinuousPqm::estimate(self, states, targets)?))
    }

    fn load_metric(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError> {
        let mut goal_norm = self.goals[0].norm.clone();
        load_normalizer(map, "goal_norm", &mut goal_norm)?;
        ContinuousPqm::load_shared(self, map)?;
        self.goals[0].norm = goal_norm;
        Ok(())
    }

    fn load_shared(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError> {
        ContinuousPqm::load_shared(self, map)
    }

    fn load_task_aimer(&mut self, k: usize, map: &TensorMap) -> std::result::Result<(), LoadError> {
        self.check_task(k)
            .map_err(|e| LoadError::Refused(e.to_string()))?;
        self.load_aimer(k, map)
    }

    fn reset_task_goal_norm(&mut self, k: usize) -> Result<()> {
        self.check_task(k)?;
        self.reset_goal_norm(k);
        Ok(())
    }

    /// Only the aimers train from now on, and the critic at
    /// [`ContinuousPqmConfig::new_task_critic_lr`] when that is set (its
    /// optimiser then starts afresh at that rate).
    fn freeze_metric(&mut self) -> Result<()> {
        self.metric_frozen = true;
        if self.critic_learns_on_frozen_metric() {
            let adam = AdamConfig {
                lr: self.config.new_task_critic_lr,
                ..self.config.adam
            };
            self.critic_opt = Adam::new(self.critic.vars(), adam)?;
        }
        Ok(())
    }
}
