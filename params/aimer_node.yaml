# aimer_node: one per task; start several with -r __node:=aimer_<task> -p task:=<task>.
aimer_node:
  ros__parameters:
    env: fetch-reach          # string, a Fetch task name: sets the state size
    task: reach               # string: the task whose goals it answers: reach | push | slide | pick_and_place, or one of task_file (a one-arm run without its aimer: the run's metric and a fresh aimer, awaiting a trainer_node new_task's weights)
    task_file: ""             # string: YAML task definitions (params/tasks.yaml) that task may name
    weights: ""               # string: run folder ("" = fresh, updated from pqm/weights)
    hidden: [512, 512, 512]   # integer[]: critic/actor hidden layers (fresh networks)
    aimer_hidden: [256, 256, 256]  # integer[]: aimer hidden layers (fresh networks)
    seed: 1                   # integer, 0..
    # Goal checks (the simulator in serve mode runs the same ones):
    workspace_min: [1.0, 0.3, 0.35]  # double[3]: lowest reachable goal (m)
    workspace_max: [1.7, 1.2, 1.0]   # double[3]: highest reachable goal (m)
    out_of_workspace: reject  # string, reject | clamp (with a warning)
    max_goal_values: 64       # integer, 1..1000000: longer goals are refused first
    # The runner's scheduling settings (every node):
    managed: false            # bool: a managed (lifecycle) node: starts unconfigured, follows ~/change_state (configure, activate, deactivate, cleanup, shutdown) as a lifecycle manager drives it; docs/DESIGN.md
    use_sim_time: true        # bool: stamps carry the simulated time fetch_sim publishes on /clock (false: wall time)
    cpu_affinity: []          # integer[], 0..1023 each: CPUs every thread of the node may use ([] = any); docs/BENCHMARKS.md "CPU affinity"
    thread_priority: 0        # integer, 0..99: 0 = default scheduling, 1..99 = SCHED_FIFO at this priority (needs CAP_SYS_NICE; else a warning)
