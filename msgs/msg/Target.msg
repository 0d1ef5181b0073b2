# An aimer's answer, published on /pqm/target: the state h(s, g) the arm
# should head for, for the goal it answers.
std_msgs/Header header
string task
# The goal answered (the Goal's values).
float32[] goal
# The episode and step of the state the target was computed from.
uint64 episode
uint32 step
# Target state s' = h(s, g), in the observation's units.
float32[] target_state
# Estimated steps from the state to the target, f(s, s', a(s, s')).
float32 steps_to_go
