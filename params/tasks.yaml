# Tasks as goal spaces on the one arm (the pick-and-place model, gripper
# free): `pqm train --tasks NAME,... --task-file params/tasks.yaml`.
#
# name:        what goals, aimers and checkpoints call the task
# coordinates: the observation coordinates its goals constrain, in goal
#              order: gripper_x, gripper_y, gripper_z, object_x, object_y,
#              object_z
# region:      where goal points are drawn: a box of half_width (m) around
#              the arm's initial gripper position (plus offset); height
#              `free` (the box's own) or `table` (the object's resting
#              height, lifted by U(0, max_lift) for a share lifted_share)
# tolerance:   reached when the Euclidean distance over the coordinates is
#              below this (m; default 0.05)
#
# The four gymnasium-robotics tasks are built in (reach, push, slide,
# pick_and_place) and need no entry; an entry of the same name redefines one.

# The object's height alone, anywhere above the table.
- name: lift
  coordinates: [object_z]
  region: {half_width: 0.15, height: table, lifted_share: 1.0, max_lift: 0.3}
  tolerance: 0.03

# Object and gripper together: the object held at the goal point.
- name: carry
  coordinates: [object_x, object_y, object_z, gripper_x, gripper_y, gripper_z]
  region: {half_width: 0.15, height: table, lifted_share: 1.0, max_lift: 0.3}
  tolerance: 0.07
