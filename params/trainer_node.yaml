# trainer_node: online HER training from pqm/transitions.
trainer_node:
  ros__parameters:
    env: fetch-reach          # string, a Fetch task name
    hidden: [512, 512, 512]   # integer[]: critic/actor hidden layers
    aimer_hidden: [256, 256, 256]  # integer[]: aimer hidden layers
    seed: 1                   # integer, 0..
    checkpoint_dir: runs/trainer   # string: run folder (model/weights.safetensors, config.yaml, resume.safetensors)
    resume: true              # bool: continue from checkpoint_dir when it holds a resume file
    opt_steps_per_episode: 20 # integer, 0..10000: optimisation steps per episode received; a cycle owes episodes_per_cycle times as many, taken once its episodes have come
    episodes_per_cycle: 2     # integer, 1..10000: episodes per cycle: its optimisation steps, then a target-network update
    cycles_per_epoch: 50      # integer, 1..1e6: cycles per row of RUN/curve.csv (the offline epoch's), scored on the simulators' test episodes that came meanwhile
    # The learner settings declared once in the core (pqm_core::continuous::knobs,
    # also `pqm train --batch-size`, ...); each one not given keeps the run's
    # value (pqm_config's, or new_task's init_weights run's), and a new_task
    # trainer keeps the run's replay_k, moved_share and moved_min_motion even
    # when given:
    batch_size: 256           # integer, 1..65536: minibatch size of each optimisation step
    buffer_size: 1000000      # integer, 1000..1e8: replay capacity in transitions (per task)
    replay_k: 4.0             # double, 0..64: HER relabelling ratio
    publish_period_s: 2.0     # double, 0.05..3600: seconds between weight publications
    checkpoint_period_s: 30.0 # double, 0.1..86400: seconds between checkpoints
    episode_len: 50           # integer: steps per episode of the feeding simulators
    tasks: []                 # string[], each of reach | push | slide | pick_and_place: further tasks with their own aimer and replay (their sims: env fetch-<task>, the same state layout as env)
    new_task: ""              # string: a new task on the one arm of init_weights (built-in or of task_file): only its aimer trains, on the frozen metric and actor, from transitions naming it (fetch_sim tasks:=[NAME]); "" = train everything
    init_weights: ""          # string: with new_task, the one-arm run folder (pqm train --tasks) to start from
    task_file: ""             # string: YAML task definitions (params/tasks.yaml) that new_task may name
    pqm_config: ""            # string: YAML of the PQM's hyper-parameters as `pqm train --pqm-config` reads it (lambda1, lambda2, action_l2, polyak, adam, ...); hidden, aimer_hidden and lr apply on top, and those of the learner settings below (batch_size, aimer_anchor_weight, ...) that are given (here, another file or -p; one left out keeps the file's); "" = the defaults
    lr: 0.0                   # double, 0..1: Adam rate of what trains (new_task: its aimer alone); 0 = the configuration's own (1e-3, or init_weights')
    hold_success: 0.0         # double, 0..1: early stopping on the test goals: once the last hold_window test episodes reach this success, training stops and the weights they ran on are kept and served; 0 = train on
    hold_window: 20           # integer, 1..100000: test episodes hold_success is taken over
    moved_share: 0.0          # double, 0..1: share of each batch from episodes whose object moved (0 = uniform, the paper; push: 0.5)
    moved_min_motion: 0.05    # double, 0..10: metres an episode's object must move to count as moved
    aimer_anchor_weight: 0.0  # double, 0..1000: weight of the aimer's anchor on the data (toward the state each relabelled goal came from); 0 = off (the paper's loss)
    new_task_critic_lr: 0.0   # double, 0..1: with new_task, the Adam rate at which the trainer's critic keeps learning from the new task's data (the actor stays frozen); 0 = frozen
    # The runner's scheduling settings (every node):
    managed: false            # bool: a managed (lifecycle) node: starts unconfigured, follows ~/change_state (configure, activate, deactivate, cleanup, shutdown) as a lifecycle manager drives it; docs/DESIGN.md
    use_sim_time: true        # bool: stamps carry the simulated time fetch_sim publishes on /clock (false: wall time)
    cpu_affinity: []          # integer[], 0..1023 each: CPUs every thread of the node may use ([] = any); docs/BENCHMARKS.md "CPU affinity"
    thread_priority: 0        # integer, 0..99: 0 = default scheduling, 1..99 = SCHED_FIFO at this priority (needs CAP_SYS_NICE; else a warning)
