# The whole suite on one machine (launch_scripts/suite.sh). `/**` applies to
# every node; a node's own section wins over it.
/**:
  ros__parameters:
    env: fetch-reach
    hidden: [512, 512, 512]
    aimer_hidden: [256, 256, 256]
fetch_sim:
  ros__parameters:
    mode: training
    clock_mode: lockstep
    # Two episodes side by side: one's DDS round trip overlaps the other's
    # physics (docs/BENCHMARKS.md); suite.sh sets 1 for --realtime and --serve.
    lanes: 2
aimer_reach:
  ros__parameters:
    task: reach
trainer_node:
  ros__parameters:
    checkpoint_dir: runs/suite/trainer
