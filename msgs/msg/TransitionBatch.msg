# One finished episode, from a simulator to the trainer on /pqm/transitions.
std_msgs/Header header
# Publisher identity; `seq` counts this simulator's batches from 0 without
# gaps, so the trainer can count what it missed.
string sim_id
uint64 seq
uint64 episode
# Environment name (fetch-reach, fetch-push, ...) and sizes.
string env
# The task whose goal the episode pursued, when the simulator's arm serves
# tasks by name (`tasks`); empty: the environment's own task.
string task
# A greedy test episode (no exploration; fetch_sim test_every): trainers
# score it (trainer_node hold_success) and never train on it. Whether it
# ended at its goal, and the weights version of the last action that drove
# it (0: weights the serving nodes started with).
bool test
bool success
uint64 weights_version
uint32 state_dim
uint32 action_dim
# (T + 1) * state_dim states, T * action_dim actions, the episode's goal.
float32[] states
float32[] actions
float32[] goal
