# The quasi-metric/actor node's command, published on /pqm/action.
std_msgs/Header header
# The episode and step of the state this action answers.
uint64 episode
uint32 step
# Action a(s, s') in [-1, 1] (Fetch: dx, dy, dz, gripper).
float32[] action
# Estimated steps to the target state, f(s, s', a).
float32 steps_to_go
# Weights version the action was computed with (0 = initial).
uint64 weights_version
