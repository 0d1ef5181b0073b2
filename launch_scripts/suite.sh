#!/usr/bin/env bash
# Starts the whole pqm suite (fetch_sim + pqm_node + one aimer per task +
# trainer_node) on one machine; Ctrl-C stops every node.
set -euo pipefail
usage() {
  cat <<'HELP'
Usage: launch_scripts/suite.sh [options]

Starts fetch_sim, pqm_node, one aimer_node per task and (unless --serve)
trainer_node, each with the params files, and writes each node's log to the
run folder. Ctrl-C (or SIGTERM) stops every node; the script exits non-zero
if a node dies during start-up.

Options:
  --task fetch-reach|fetch-push   the simulated task (default fetch-reach)
  --serve                  serve a trained checkpoint in real time, no trainer
                           (default checkpoint: checkpoints/<task>-pqm)
  --tasks LIST             with --serve: one arm serving several tasks, e.g.
                           reach,push,pick_and_place: fetch_sim on the
                           pick-and-place model takes the goals of each, one
                           aimer_node per task answers its own on the one
                           metric (default checkpoint:
                           checkpoints/fetch-multitask-pqm-v2)
  --learn-task NAME        with --tasks: a new task goes live on the arm (one
                           of --task-file, e.g. lift): a training fetch_sim,
                           pqm_node and aimer in namespace /learn_NAME feed
                           trainer_node new_task:=NAME, which trains its
                           aimer alone on the served metric; the served arm
                           takes NAME's goals too, answered once the
                           trainer's weights arrive. Test episodes are
                           logged to RUN/learn_NAME_episodes.csv
  --hold-success R         with --learn-task: once the last --hold-window
                           test episodes reach this success, the trainer
                           stops and keeps serving the weights they ran on
                           (default 0.8; 0: train on)
  --hold-window N          test episodes the hold is judged on (default 30)
  --learn-lr R             with --learn-task: the new aimer's Adam rate
                           (default: the served run's)
  --learn-anchor-weight W  with --learn-task: the new aimer's anchor on the
                           data (trainer_node aimer_anchor_weight; default 5,
                           which keeps the new aimer from falling off without
                           a hold: docs/RESULTS.md; 0 = the paper's loss)
  --learn-critic-lr R      with --learn-task: the trainer's copy of the
                           critic keeps learning from the new task's data at
                           this Adam rate (trainer_node new_task_critic_lr;
                           default 0: frozen); the actor stays, so the
                           served tasks' targets and actions do not change
                           (their steps-to-go estimates take the trainer's
                           critic)
  --task-file FILE         task definitions for --learn-task (default
                           params/tasks.yaml)
  --weights DIR            the checkpoint run folder to serve
  --domain-id N            DDS domain (default: $ROS_DOMAIN_ID, else 0)
  --params FILE            an extra params file, applied after the defaults
  --run DIR                run folder for logs (default runs/suite-<time>)
  --realtime               train with the 25 Hz real-time clock instead of lockstep
  --also-task TASK         training, multi-task: one more task with the same
                           state layout (fetch-push, fetch-slide and
                           fetch-pick-and-place share one); its fetch_sim,
                           pqm_node and aimer_node run in namespace /<task>,
                           their transitions and weights go to the one
                           trainer, which trains an aimer per task (repeatable)
  --control-cpus LIST      pin the control path (fetch_sim, pqm_node) to these
                           CPUs, e.g. 1 or 2,3, and the trainer to the others
                           (each node's cpu_affinity): a control step's DDS
                           hops then stay on one CPU (docs/BENCHMARKS.md,
                           "CPU affinity"). The aimers go with the control
                           path when training (the trainer keeps the other
                           CPUs busy) and to the other CPUs with --serve
                           (free there: the control CPU keeps to itself)
  --aimer-cpus LIST        pin the aimers to these CPUs instead (with
                           --control-cpus)
  --camera-hz HZ           fetch_sim's camera rate (camera/image_raw,
                           camera/camera_info; default 10 with --serve, 0
                           when training); with --control-cpus its rendering
                           thread runs on the other CPUs
  -h, --help               this text
HELP
}
root="$(cd "$(dirname "$0")/.." && pwd)"
camera_hz="" tasks="" learn="" hold_success=0.8 hold_window=30 learn_lr=0.0 learn_critic_lr=0.0 learn_anchor=5.0 task_file="" task=fetch-reach serve=0 weights="" domain="${ROS_DOMAIN_ID:-0}" extra="" run="" clock=lockstep also=() control_cpus="" aimer_cpus=""
while [ $# -gt 0 ]; do
  case "$1" in
    --task) task="$2"; shift 2 ;;
    --serve) serve=1; shift ;;
    --tasks) tasks="$2"; shift 2 ;;
    --learn-task) learn="$2"; shift 2 ;;
    --hold-success) hold_success="$2"; shift 2 ;;
    --hold-window) hold_window="$2"; shift 2 ;;
    --learn-lr) learn_lr="$2"; shift 2 ;;
    --learn-critic-lr) learn_critic_lr="$2"; shift 2 ;;
    --learn-anchor-weight) learn_anchor="$2"; shift 2 ;;
    --task-file) task_file="$2"; shift 2 ;;
    --camera-hz) camera_hz="$2"; shift 2 ;;
    --weights) weights="$2"; shift 2 ;;
    --domain-id) domain="$2"; shift 2 ;;
    --params) extra="$2"; shift 2 ;;
    --run) run="$2"; shift 2 ;;
    --realtime) clock=realtime; shift ;;
    --also-task) also+=("$2"); shift 2 ;;
    --control-cpus) control_cpus="$2"; shift 2 ;;
    --aimer-cpus) aimer_cpus="$2"; shift 2 ;;
    -h|--help) usage; exit 0 ;;
    *) echo "suite.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
for t in "$task" "${also[@]}"; do
  case "$t" in fetch-reach|fetch-push|fetch-slide|fetch-pick-and-place) ;; *) echo "suite.sh: task $t: expected fetch-reach, fetch-push, fetch-slide or fetch-pick-and-place" >&2; exit 2 ;; esac
done
if [ "${#also[@]}" -gt 0 ] && [ "$serve" = 1 ]; then
  echo "suite.sh: --also-task is for training (serve one task per suite)" >&2; exit 2
fi
served=()
if [ -n "$tasks" ]; then
  [ "$serve" = 1 ] || { echo "suite.sh: --tasks serves one arm (add --serve); training runs one task per simulator (--also-task)" >&2; exit 2; }
  IFS=, read -r -a served <<<"$tasks"
  for t in "${served[@]}"; do
    case "$t" in reach|push|slide|pick_and_place) ;; *) echo "suite.sh: --tasks: unknown task $t (expected reach, push, slide, pick_and_place; a task of a task file goes live with --learn-task)" >&2; exit 2 ;; esac
  done
  task=fetch-pick-and-place
  weights="${weights:-$root/checkpoints/fetch-multitask-pqm-v2}"
fi
if [ -n "$learn" ]; then
  [ "${#served[@]}" -gt 0 ] || { echo "suite.sh: --learn-task goes with --serve --tasks (a new task on the one arm)" >&2; exit 2; }
  [[ "$learn" =~ ^[A-Za-z0-9_]+$ ]] || { echo "suite.sh: --learn-task $learn: expected a task name (letters, digits, _)" >&2; exit 2; }
  task_file="$(cd "$(dirname "${task_file:-$root/params/tasks.yaml}")" && pwd)/$(basename "${task_file:-$root/params/tasks.yaml}")"
  [ -f "$task_file" ] || { echo "suite.sh: --task-file $task_file does not exist" >&2; exit 2; }
fi
short="${task#fetch-}"; short="${short//-/_}"
bin="${PQM_BIN_DIR:-$root/target/release}"
for b in fetch_sim pqm_node aimer_node trainer_node; do
  [ -x "$bin/$b" ] || { echo "suite.sh: $bin/$b is missing: run ./scripts/setup.sh (or set PQM_BIN_DIR)" >&2; exit 2; }
done
run="${run:-$root/runs/suite-$(date +%Y%m%d-%H%M%S)}"
mkdir -p "$run"
export ROS_DOMAIN_ID="$domain"
common=(--params-file "$root/params/suite.yaml")
[ -n "$extra" ] && common+=(--params-file "$extra")
if [ "$serve" = 1 ]; then
  weights="${weights:-$root/checkpoints/${task}-pqm}"
  [ -f "$weights/model/weights.safetensors" ] || { echo "suite.sh: no checkpoint at $weights (expected model/weights.safetensors)" >&2; exit 2; }
  set_common=(-p "env:=$task" -p "weights:=$weights")
  sim_args=(-p mode:=serve -p clock_mode:=realtime -p lanes:=1 -p "camera_hz:=${camera_hz:-10.0}")
  if [ "${#served[@]}" -gt 0 ]; then
    all=("${served[@]}"); [ -n "$learn" ] && all+=("$learn") && sim_args+=(-p "task_file:=$task_file")
    list="${all[*]}"; sim_args+=(-p "tasks:=[${list// /, }]")
  fi
  # Serving holds the gripper still once the goal holds (pqm_node hold_at_goal).
  pqm_args=(-p max_target_lag_steps:=5 -p target_wait_s:=0.02 -p hold_at_goal:=true)
else
  set_common=(-p "env:=$task")
  sim_args=(-p mode:=training -p "clock_mode:=$clock" -p "camera_hz:=${camera_hz:-0.0}")
  # Lanes (params/suite.yaml) run episodes side by side in lockstep only.
  [ "$clock" = realtime ] && sim_args+=(-p lanes:=1)
  pqm_args=()
fi
# --control-cpus: the control path on those CPUs, the trainer on the rest;
# the aimers with the control path when training, on the rest when serving
# (measured: docs/BENCHMARKS.md, "CPU affinity"), or on --aimer-cpus.
cpu_list() { # option value
  [[ "$2" =~ ^[0-9]+(,[0-9]+)*$ ]] || { echo "suite.sh: $1 $2: expected CPU numbers separated by commas, e.g. 1 or 2,3" >&2; exit 2; }
}
control_pin=() trainer_pin=() aimer_pin=()
if [ -n "$aimer_cpus" ] && [ -z "$control_cpus" ]; then
  echo "suite.sh: --aimer-cpus goes with --control-cpus" >&2; exit 2
fi
if [ -n "$control_cpus" ]; then
  cpu_list --control-cpus "$control_cpus"
  control_pin=(-p "cpu_affinity:=[$control_cpus]")
  rest=""
  for c in $(seq 0 $(($(nproc) - 1))); do
    [[ ",$control_cpus," == *",$c,"* ]] || rest="${rest:+$rest,}$c"
  done
  [ -n "$rest" ] && trainer_pin=(-p "cpu_affinity:=[$rest]") && sim_args+=(-p "camera_cpu_affinity:=[$rest]")
  aimer_pin=("${control_pin[@]}")
  [ "$serve" = 1 ] && [ -n "$rest" ] && aimer_pin=("${trainer_pin[@]}")
  if [ -n "$aimer_cpus" ]; then
    cpu_list --aimer-cpus "$aimer_cpus"
    aimer_pin=(-p "cpu_affinity:=[$aimer_cpus]")
  fi
fi
pids=()
names=()
start() { # name binary args...
  local name="$1" b="$2"; shift 2
  local pin=("${control_pin[@]}")
  [ "$b" = trainer_node ] && pin=("${trainer_pin[@]}")
  [ "$b" = aimer_node ] && pin=("${aimer_pin[@]}")
  "$bin/$b" --ros-args "${common[@]}" "$@" "${pin[@]}" >"$run/$name.log" 2>&1 &
  pids+=($!); names+=("$name")
}
stop_all() {
  for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
  for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
}
trap 'stop_all; echo "suite stopped; logs in $run"; exit 0' INT TERM
if [ "$serve" = 0 ]; then
  tasks=""
  for t in "${also[@]}"; do s="${t#fetch-}"; tasks="${tasks:+$tasks, }${s//-/_}"; done
  start trainer trainer_node -r __node:=trainer_node "${set_common[@]}" -p "checkpoint_dir:=$run/trainer" -p "tasks:=[$tasks]"
fi
start pqm pqm_node -r __node:=pqm_node "${set_common[@]}" "${pqm_args[@]}"
for s in "${served[@]:-$short}"; do
  start "aimer_$s" aimer_node -r "__node:=aimer_$s" "${set_common[@]}" -p "task:=$s"
done
if [ -n "$learn" ]; then
  # The new task: its aimer on the served arm, and a training arm of its own
  # (namespace /learn_NAME) whose transitions reach the one trainer.
  tf=(-p "task_file:=$task_file")
  start "aimer_$learn" aimer_node -r "__node:=aimer_$learn" "${set_common[@]}" -p "task:=$learn" "${tf[@]}"
  start trainer trainer_node -r __node:=trainer_node -p "env:=$task" -p "new_task:=$learn" -p "init_weights:=$weights" "${tf[@]}" -p "checkpoint_dir:=$run/trainer_$learn" -p "hold_success:=$hold_success" -p "hold_window:=$hold_window" -p "lr:=$learn_lr" -p "new_task_critic_lr:=$learn_critic_lr" -p "aimer_anchor_weight:=$learn_anchor"
  ns=(-r "__ns:=/learn_$learn" -r pqm/transitions:=/pqm/transitions -r pqm/weights:=/pqm/weights)
  start "learn_pqm" pqm_node "${ns[@]}" -r __node:=pqm_node "${set_common[@]}"
  start "learn_aimer" aimer_node "${ns[@]}" -r "__node:=aimer_$learn" "${set_common[@]}" -p "task:=$learn" "${tf[@]}"
fi
# Further tasks: their own namespace, transitions and weights shared.
for t in "${also[@]}"; do
  s="${t#fetch-}"; s="${s//-/_}"
  ns=(-r "__ns:=/$s" -r pqm/transitions:=/pqm/transitions -r pqm/weights:=/pqm/weights)
  start "pqm_$s" pqm_node "${ns[@]}" -r __node:=pqm_node -p "env:=$t"
  start "aimer_$s" aimer_node "${ns[@]}" -r "__node:=aimer_$s" -p "env:=$t" -p "task:=$s"
done
sleep 1
start sim fetch_sim -r __node:=fetch_sim -p "env:=$task" "${sim_args[@]}"
if [ -n "$learn" ]; then
  start "learn_sim" fetch_sim "${ns[@]}" -r __node:=fetch_sim -p "env:=$task" -p mode:=training -p clock_mode:=lockstep -p lanes:=1 -p camera_hz:=0.0 -p "tasks:=[$learn]" "${tf[@]}" -p test_every:=5 -p "stats_file:=$run/learn_${learn}_episodes.csv" -p "sim_id:=learn_$learn"
fi
for t in "${also[@]}"; do
  s="${t#fetch-}"; s="${s//-/_}"
  start "sim_$s" fetch_sim -r "__ns:=/$s" -r pqm/transitions:=/pqm/transitions -r pqm/weights:=/pqm/weights -r __node:=fetch_sim -p "env:=$t" "${sim_args[@]}" -p "sim_id:=$s"
done
sleep 2
for i in "${!pids[@]}"; do
  if ! kill -0 "${pids[$i]}" 2>/dev/null; then
    echo "suite.sh: ${names[$i]} died at start-up:" >&2
    tail -n 20 "$run/${names[$i]}.log" >&2
    stop_all
    exit 1
  fi
done
echo "suite running on domain $domain (${names[*]}); logs in $run; Ctrl-C stops it"
while :; do
  for i in "${!pids[@]}"; do
    if ! kill -0 "${pids[$i]}" 2>/dev/null; then
      echo "suite.sh: ${names[$i]} exited; stopping the suite (log: $run/${names[$i]}.log)" >&2
      stop_all; exit 1
    fi
  done
  sleep 1
done
