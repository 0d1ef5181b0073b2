# pqm continuous-control run: epoch 3, env steps 15000, optimisation steps 6000, dropped episodes 0
env: fetch-reach
algo: pqm
seed: 1
epochs: 3
cycles_per_epoch: 50
episodes_per_cycle: 2
opt_steps_per_cycle: 40
test_episodes: 20
random_eps: 0.3
noise_eps: 0.2
buffer_size: 1000000
replay_k: 4.0
goal_tolerance: 0.05
pqm:
  hidden:
  - 128
  - 128
  - 128
  aimer_hidden:
  - 128
  - 128
  lambda1: 500.0
  lambda2: 50.0
  action_l2: 1.0
  aimer_target_weight: 1.0
  polyak: 0.95
  batch_size: 256
  adam:
    lr: 0.001
    beta1: 0.9
    beta2: 0.999
    eps: 1e-8
ddpg:
  hidden:
  - 128
  - 128
  - 128
  action_l2: 1.0
  polyak: 0.95
  batch_size: 256
  adam:
    lr: 0.001
    beta1: 0.9
    beta2: 0.999
    eps: 1e-8
