# fetch_sim: the MuJoCo Fetch simulation (`fetch_sim --help` lists every
# parameter with its type, default and allowed range).
fetch_sim:
  ros__parameters:
    env: fetch-reach          # string, fetch-reach | fetch-push | fetch-slide | fetch-pick-and-place
    mode: training            # string, training (own goals, resets, transitions) | serve (goals from pqm/goal)
    clock_mode: lockstep      # string, lockstep (wait for each step's action) | realtime (rate_hz, latest action)
    rate_hz: 25.0             # double, 1..1000: real-time step rate (Fetch control period 0.04 s)
    action_timeout_s: 0.5     # double, 0.001..60: hold a zero action after this long without one
    episode_len: 50           # integer, 1..100000: steps per episode (training) or per goal (serve)
    test_every: 10            # integer, 0..: every n-th training episode is a greedy test episode (0: never)
    grasped_start_share: 0.0  # double, 0..1: training, pick-and-place: share of training episodes starting with the object held (HER paper's aid; 0 = the paper's)
    grasped_start_max_lift: 0.1 # double, 0.02..0.45: training, pick-and-place: the most (m) a grasped start lifts the object, U(0.02, this)
    max_episodes: 0           # integer, 0..: stop after this many episodes (0: until SIGINT)
    seed: 1                   # integer, 0..: seed of resets and goals
    policy: external          # string, external (pqm/action) | random | zero (no policy node)
    reset_on_goal: false      # bool: serve mode starts each goal from a fresh scene (false: from where the arm is; ~/reset gives a new scene)
    tasks: []                 # string array: the tasks the one arm of `env` takes goals of, by name (built-in reach|push|slide|pick_and_place, or task_file's); serve: one aimer_node each, others refused and counted; training: one task; []: the env's own task
    task_file: ""             # string: YAML task definitions (params/tasks.yaml) that `tasks` may name
    sim_id: ""                # string: identity on transitions (default: node name and pid)
    stats_file: ""            # string: CSV of finished episodes ("" = none)
    lanes: 1                  # integer, 1..16: lockstep training: episodes side by side, each on its own simulation (one lane's DDS round trip overlaps another's physics); >1 needs mode training, clock_mode lockstep, policy external
    fault_every: 0            # integer, 0..: fault injection for drills: every n-th episode's 10th step made unstable (0: off)
    assets: ""                # string: folder with fetch/*.xml ("" = $PQM_FETCH_ASSETS, then .deps/assets)
    clicked_point_task: ""    # string: serve: the task of goals given as geometry_msgs/PointStamped on /clicked_point (rviz2's Publish Point; frame world, base_link or table); "" = off
    goal_pose_task: ""        # string: serve: the task of goals given as geometry_msgs/PoseStamped on /goal_pose (its position); "" = off
    teleop_stamped: true      # bool: serve: cmd_twist carries geometry_msgs/TwistStamped (false: plain Twist, in base_link), as teleop_twist_keyboard's `stamped`
    teleop_timeout_s: 0.5     # double, 0.01..60: serve: a teleop command moves the idle gripper this long
    action_result_keep_s: 900.0 # double, 0..1e9: serve: seconds an ended goal's result stays available to the goal action's get_result
    # The camera (sensor_msgs/Image on camera/image_raw, CameraInfo on camera/camera_info):
    camera_hz: 0.0            # double, 0..60: frames per second, rendered on their own thread (0: off, no renderer made)
    camera_width: 320         # integer, 1..4096: image width in pixels
    camera_height: 240        # integer, 1..4096: image height in pixels
    camera_name: ""           # string: a camera of the MuJoCo model (e.g. head_camera_rgb); "" = a fixed view of the table, the arm and the goal
    camera_cpu_affinity: []   # integer[], 0..1023 each: CPUs of the rendering thread ([] = the node's cpu_affinity); always SCHED_IDLE, below every other thread
    # Serve mode's goal checks, the same as the aimers' (set them in `/**`
    # of a suite file so both agree):
    workspace_min: [1.0, 0.3, 0.35]  # double[3]: lowest reachable goal (m)
    workspace_max: [1.7, 1.2, 1.0]   # double[3]: highest reachable goal (m)
    out_of_workspace: reject  # string, reject | clamp (with a warning)
    max_goal_values: 64       # integer, 1..1000000: longer goals are refused first
    # The runner's scheduling settings (every node):
    managed: false            # bool: a managed (lifecycle) node: starts unconfigured, follows ~/change_state (configure, activate, deactivate, cleanup, shutdown) as a lifecycle manager drives it; docs/DESIGN.md
    use_sim_time: true        # bool: stamps carry the simulated time fetch_sim publishes on /clock (false: wall time)
    cpu_affinity: []          # integer[], 0..1023 each: CPUs every thread of the node may use ([] = any); docs/BENCHMARKS.md "CPU affinity"
    thread_priority: 0        # integer, 0..99: 0 = default scheduling, 1..99 = SCHED_FIFO at this priority (needs CAP_SYS_NICE; else a warning)
