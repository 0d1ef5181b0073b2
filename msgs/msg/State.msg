# The simulator's state after a step, published on /pqm/state.
std_msgs/Header header
# Episode id (unique per simulator run) and step within the episode (0 = reset).
# Episode 0: the robot is idle (serving, no goal); its step counts idle steps.
uint64 episode
uint32 step
# Full observation vector s (Fetch: 10 for reach, 25 for the object tasks).
float32[] observation
# The achieved goal: the task's goal coordinates of the observation.
float32[] achieved_goal
# The episode's goal currently pursued (empty when none).
float32[] desired_goal
# True in training episodes: the policy explores. False in test episodes
# and when serving: the policy acts greedily.
bool explore
