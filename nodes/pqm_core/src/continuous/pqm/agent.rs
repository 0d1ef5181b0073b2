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
            (&self.aimer, "aimer".to_string()),
        ];
        nets.extend(self.extra.iter().map(|a| (&a.net, aimer_prefix(&a.task))));
        nets
    }
}

/// `(&Mlp, &str)` pairs for [`named_all`] and [`load_all`].
fn borrowed<'a>(nets: &'a [(&'a Mlp, String)]) -> Vec<(&'a Mlp, &'a str)> {
    nets.iter().map(|(n, p)| (*n, p.as_str())).collect()
}

impl ContinuousPqm {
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
            let aimer = self.train_aimer_step(task, buffer, rng)?;
            return Ok(StepLosses {
                aimer,
                ..StepLosses::default()
            });
        }
        self.train_task_step(task, buffer, rng)
    }

    /// The critic's and actor's targets follow once per cycle (none on a
    /// frozen metric).
    fn end_cycle(&mut self) -> Result<()> {
        if self.metric_frozen {
            return Ok(());
        }
        self.update_targets()
    }

    fn weights(&self) -> Result<Vec<(String, Tensor)>> {
        let mut out = named_all(&borrowed(&self.nets()));
        if let Some(task) = &self.task {
            out.extend(self.aimer.named_tensors(&aimer_prefix(task)));
        }
        out.extend(input_normalizer_tensors(&self.state_norm, &self.goal_norm)?);
        for a in &self.extra {
            if let Some(g) = &a.goal {
                out.extend(normalizer_tensors(&g.norm, &goal_norm_prefix(&a.task))?);
            }
        }
        Ok(out)
    }

    fn optimizer_state(&self) -> Result<Vec<(String, Tensor)>> {
        let mut out = self.critic_opt.named_tensors("critic_opt")?;
        out.extend(self.actor_opt.named_tensors("actor_opt")?);
        out.extend(self.aimer_opt.named_tensors("aimer_opt")?);
        for a in &self.extra {
            out.extend(a.opt.named_tensors(&format!("aimer_opt@{}", a.task))?);
        }
        Ok(out)
    }

    fn load_optimizer_state(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError> {
        self.critic_opt.load_named(map, "critic_opt")?;
        self.actor_opt.load_named(map, "actor_opt")?;
        self.aimer_opt.load_named(map, "aimer_opt")?;
        for a in &mut self.extra {
            a.opt.load_named(map, &format!("aimer_opt@{}", a.task))?;
        }
        Ok(())
    }

    fn load_weights(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError> {
        let (mut state_norm, mut goal_norm) = (self.state_norm.clone(), self.goal_norm.clone());
        load_input_normalizers(map, &mut state_norm, &mut goal_norm)?;
        let mut task_norms = Vec::new();
        for a in &self.extra {
            if let Some(g) = &a.goal {
                let mut norm = g.norm.clone();
                load_normalizer(map, &goal_norm_prefix(&a.task), &mut norm)?;
                task_norms.push(norm);
            }
        }
        load_all(map, &borrowed(&self.nets()))?;
        (self.state_norm, self.goal_norm) = (state_norm, goal_norm);
        let mut norms = task_norms.into_iter();
        for a in &mut self.extra {
            if let Some(g) = a.goal.as_mut() {
                g.norm = norms.next().expect("one per task with its own goals");
            }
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
        let mut goal_norm = self.goal_norm.clone();
        load_normalizer(map, "goal_norm", &mut goal_norm)?;
        ContinuousPqm::load_shared(self, map)?;
        self.goal_norm = goal_norm;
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

    fn freeze_metric(&mut self) -> Result<()> {
        self.metric_frozen = true;
        Ok(())
    }
}
