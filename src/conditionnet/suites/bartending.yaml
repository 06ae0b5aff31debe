# The bartending suite: the paper's (Im)PerfectPour skills, objects and task, the pre/post relations used by
# swap augmentation (paper, Data augmentation), the recoveries and the monitoring scenarios. Read by
# conditionnet.suites.load_suite (no torch needed); the schema is in docs/suites.md.
name: bartending
description: Franka Panda bartending task (pick up bottle, pour juice, place bottle, pick up cloth, wipe, place cloth)
simulator: bartending
paraphrases: paraphrases/bartending.yaml
objects: [bottle, juice, cup, table, cloth]
verbs: [pick up, pour, place, wipe]
# core / approach: the labels of the action's core-motion and approach nodes in the behaviour tree
actions:
  - {text: pick up bottle, verb: pick up, objects: [bottle], core: Grasp and lift}
  - {text: pour juice into cup, verb: pour, objects: [juice, cup], core: Tilt, approach: Approach Cup}
  - {text: place bottle on table, verb: place, objects: [bottle, table], core: Lower and release}
  - {text: pick up cloth, verb: pick up, objects: [cloth], core: Grasp and lift}
  - {text: wipe table, verb: wipe, objects: [table], core: Wipe strokes}
  - {text: place cloth on table, verb: place, objects: [cloth, table], core: Lower and release}
# the behaviour tree's branches, highest priority first
task:
  - pick up bottle
  - pour juice into cup
  - place bottle on table
  - pick up cloth
  - wipe table
  - place cloth on table
chains:
  - [pick up bottle, pour juice into cup, place bottle on table]
  - [pick up cloth, wipe table, place cloth on table]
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
# When an action's effect check fails. A pick-up whose effect is missing (grasp missed, object slipped):
# grasp again, twice at most. A pour whose effect is missing (spill, nothing in the cup): the juice is
# gone, so clean up with the task's own later steps (run now and marked done). Every other action: one retry.
recoveries:
  pick up bottle: {name: re-grasp bottle, actions: [pick up bottle], tries: 2}
  pick up cloth: {name: re-grasp cloth, actions: [pick up cloth], tries: 2}
  pour juice into cup: {name: wipe spill, actions: [place bottle on table, pick up cloth, wipe table]}
# what the simulator (and the symbolic world) can do to the scene during a run
perturbations: [remove_object, push_arm, offset_next_grasp, drop_held, knock_over]
# monitoring scenarios: perturbations fired at a phase tick of an action, and the outcome the monitor must reach
scenarios:
  - name: nominal
    description: the bartending task without disturbance
    expected: {task_result: finished}
  - name: push_spill
    description: "a person pushes the arm sideways in the middle of the pour: juice lands on the table"
    triggers:
      - {perturbation: push_arm, params: {force: [0.0, 45.0, 0.0], ticks: 10}, action: pour juice into cup, phase: core, tick: 7}
    expected:
      anomalies: [[pour juice into cup, post]]
      decision: wipe spill
      next_action: place bottle on table
      task_result: finished_with_recovery
  - name: bottle_removed
    description: a person takes the bottle away while the arm approaches it
    triggers:
      - {perturbation: remove_object, params: {name: bottle}, action: pick up bottle, phase: pre, tick: 4}
    expected:
      anomalies: [[pick up bottle, pre]]
      decision: halt pick up bottle
      next_action: pick up cloth
      next_action_if_done: Idle
      task_result: idle
      not_done: [pick up bottle, pour juice into cup, place bottle on table]
  - name: cloth_grasp_fail
    description: "the first cloth grasp closes above the cloth (the paper's example): re-pick"
    triggers:
      - {perturbation: offset_next_grasp, params: {offset: [0.0, 0.0, 0.05]}, action: pick up cloth, phase: pre, tick: 0}
    expected:
      anomalies: [[pick up cloth, post]]
      decision: re-grasp cloth
      next_action: pick up cloth
      task_result: finished_with_recovery
  - name: cup_missing
    description: a person takes the cup away while the bottle is carried to it
    triggers:
      - {perturbation: remove_object, params: {name: cup}, action: pour juice into cup, phase: pre, tick: 3}
    expected:
      anomalies: [[pour juice into cup, pre]]
      decision: halt pour
      next_action: place bottle on table
      task_result: idle
      not_done: [pour juice into cup]
  - name: drop_carrying
    description: "the lifted bottle slips out of the hand as the carry to the cup begins: re-grasp, then pour"
    triggers:
      - {perturbation: drop_held, action: pour juice into cup, phase: pre, tick: 0}
    expected:
      anomalies: [[pour juice into cup, pre]]
      decision: redo pick up bottle
      next_action: pick up bottle
      task_result: finished_with_recovery
