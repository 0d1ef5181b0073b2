# A goal for one task, published on /pqm/goal. The aimer of that task
# answers with a target state; other aimers ignore it.
builtin_interfaces/Time stamp
# Task name: reach, push, slide or pick_and_place (the aimer's `task` parameter).
string task
# Target value of each of the task's goal coordinates, in order
# (Fetch: the x, y, z position in metres of the gripper or the object).
float64[] values
