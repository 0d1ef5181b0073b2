# pqm_node: quasi-metric and actor.
pqm_node:
  ros__parameters:
    env: fetch-reach          # string, a Fetch task name: sets the state size
    weights: ""               # string: run folder of `pqm train` / trainer_node ("" = fresh, updated from pqm/weights)
    hidden: [512, 512, 512]   # integer[], 1..8192 each: critic/actor hidden layers (fresh networks)
    aimer_hidden: [256, 256, 256]  # integer[], 1..8192 each: aimer hidden layers (fresh networks)
    seed: 1                   # integer, 0..: seed of fresh networks and exploration
    random_eps: 0.3           # double, 0..1, dynamic: probability of a random action on training states
    noise_eps: 0.2            # double, 0..1, dynamic: std of the action noise on training states
    target_wait_s: 0.5        # double, 0..60: how long a state waits for its step's target
    max_target_lag_steps: 0   # integer, 0..1000: then accept a target this many steps old (real time: a few)
    act_on_latest_target: false # bool: act at once on a target up to max_target_lag_steps old (aimer off the critical path)
    hold_at_goal: false       # bool, dynamic: greedy states already at their goal get no gripper motion (fingers kept): the object stays (ours; suite.sh --serve sets true)
    goal_tolerance_m: 0.05    # double, 0..1, dynamic: hold_at_goal's distance between achieved and desired goal (Fetch's success threshold)
    cmd_twist: true           # bool: also publish each action as geometry_msgs/TwistStamped on pqm/cmd_twist (base_link; MoveIt Servo's delta_twist_cmds when remapped)
    control_period_s: 0.04    # double, 0.001..10: the control period the twist's velocity is over (Fetch: 0.04 s)
    twist_max_speed_m_s: 0.5  # double, 0..100, dynamic: the twist's speed cap in m/s (direction kept; a full Fetch step is 1.25 m/s)
    gripper_action: ""        # string: send the finger command as control_msgs/action/GripperCommand goals to this action (e.g. /gripper_controller/gripper_cmd); "" = off
    gripper_closed_m: 0.0     # double, 0..1: the gap of a closed gripper (finger command -1)
    gripper_open_m: 0.1       # double, 0..1: the gap of an open gripper (finger command 1; Fetch's 0.1 m)
    gripper_max_effort: 60.0  # double, 0..10000: the effort in N the gripper may use (Fetch: 35-100 N)
    # The runner's scheduling settings (every node):
    managed: false            # bool: a managed (lifecycle) node: starts unconfigured, follows ~/change_state (configure, activate, deactivate, cleanup, shutdown) as a lifecycle manager drives it; docs/DESIGN.md
    use_sim_time: true        # bool: stamps carry the simulated time fetch_sim publishes on /clock (false: wall time)
    cpu_affinity: []          # integer[], 0..1023 each: CPUs every thread of the node may use ([] = any); docs/BENCHMARKS.md "CPU affinity"
    thread_priority: 0        # integer, 0..99: 0 = default scheduling, 1..99 = SCHED_FIFO at this priority (needs CAP_SYS_NICE; else a warning)
