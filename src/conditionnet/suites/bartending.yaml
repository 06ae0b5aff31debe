# The bartending suite: the paper's (Im)PerfectPour skills, objects and task, plus the pre/post relations
# used by swap augmentation (paper, Data augmentation). Read by conditionnet.suites.load_suite (no torch needed).
name: bartending
description: Franka Panda bartending task (pick up bottle, pour juice, place bottle, pick up cloth, wipe, place cloth)
objects: [bottle, juice, cup, table, cloth]
verbs: [pick up, pour, place, wipe]
actions:
  - {text: pick up bottle, verb: pick up, objects: [bottle]}
  - {text: pour juice into cup, verb: pour, objects: [juice, cup]}
  - {text: place bottle on table, verb: place, objects: [bottle, table]}
  - {text: pick up cloth, verb: pick up, objects: [cloth]}
  - {text: wipe table, verb: wipe, objects: [table]}
  - {text: place cloth on table, verb: place, objects: [cloth, table]}
task:
  - pick up bottle
  - pour juice into cup
  - place bottle on table
  - pick up cloth
  - wipe table
  - place cloth on table
# "post_of: A, pre_of: B": the state after A succeeds is the state before B (an effect frame of A is a
# precondition frame of B, and vice versa for swapped samples).
relations:
  - {post_of: pick up bottle, pre_of: pour juice into cup}
  - {post_of: pour juice into cup, pre_of: place bottle on table}
  - {post_of: place bottle on table, pre_of: pick up bottle}
  - {post_of: place bottle on table, pre_of: pick up cloth}
  - {post_of: pick up cloth, pre_of: wipe table}
  - {post_of: wipe table, pre_of: place cloth on table}
  - {post_of: place cloth on table, pre_of: pick up cloth}
