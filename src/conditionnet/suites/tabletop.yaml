# The tabletop suite: the five manipulation skills of the FAILURE dataset (FINO-Net: place, pour, push,
# put in, put on) with the pick-ups that hand them their objects, on the simulated Panda's table
# (conditionnet.sim.tabletop). Read by conditionnet.suites.load_suite (no torch needed); the schema is in
# docs/suites.md, the simulator in docs/simulation.md ("The tabletop suite").
name: tabletop
description: Franka Panda tabletop task (pour balls from a cup into a bowl, place the cup, push a block to a mark, put a cube in a box, put a brick on the block)
simulator: tabletop
paraphrases: paraphrases/tabletop.yaml
objects: [cup, balls, bowl, table, block, mark, cube, box, brick]
verbs: [pick up, pour, place, push, put]
# core / approach: the labels of the action's core-motion and approach nodes in the behaviour tree
actions:
  - {text: pick up cup, verb: pick up, objects: [cup], core: Grasp and lift}
  - {text: pour balls into bowl, verb: pour, objects: [balls, bowl], core: Tilt, approach: Approach Bowl}
  - {text: place cup on table, verb: place, objects: [cup, table], core: Lower and release}
  - {text: push block to mark, verb: push, objects: [block, mark], core: Push stroke, approach: Approach Block}
  - {text: pick up cube, verb: pick up, objects: [cube], core: Grasp and lift}
  - {text: put cube in box, verb: put, objects: [cube, box], core: Lower and release}
  - {text: pick up brick, verb: pick up, objects: [brick], core: Grasp and lift}
  - {text: put brick on block, verb: put, objects: [brick, block], core: Lower and release}
# the behaviour tree's branches, highest priority first
task:
  - pick up cup
  - pour balls into bowl
  - place cup on table
  - push block to mark
  - pick up cube
  - put cube in box
  - pick up brick
  - put brick on block
chains:
  - [pick up cup, pour balls into bowl, place cup on table]
  - [push block to mark]
  - [pick up cube, put cube in box]
  - [pick up brick, put brick on block]
# "post_of: A, pre_of: B": the state after A succeeds is the state before B. Only within a chain (and the
# cup's place back to its pick-up): across chains it depends on the order the chains run in. The cup held
# after its pick-up is also the place's precondition, so a cup that slips out while carried to its place
# is picked up again.
relations:
  - {post_of: pick up cup, pre_of: pour balls into bowl}
  - {post_of: pick up cup, pre_of: place cup on table}
  - {post_of: pour balls into bowl, pre_of: place cup on table}
  - {post_of: place cup on table, pre_of: pick up cup}
  - {post_of: pick up cube, pre_of: put cube in box}
  - {post_of: pick up brick, pre_of: put brick on block}
# When an action's effect check fails. A pick-up that missed: grasp again, twice at most. A pour whose balls
# missed the bowl: they are gone, so set the cup down. A push short of the mark: push again from where the
# block stopped. A put that missed (the cube beside the box, the brick off the block): pick it up and put
# it again. Every other action: one retry.
recoveries:
  pick up cup: {name: re-grasp cup, actions: [pick up cup], tries: 2}
  pick up cube: {name: re-grasp cube, actions: [pick up cube], tries: 2}
  pick up brick: {name: re-grasp brick, actions: [pick up brick], tries: 2}
  pour balls into bowl: {name: set cup down, actions: [place cup on table]}
  push block to mark: {name: push again, actions: [push block to mark], tries: 2}
  put cube in box: {name: put cube again, actions: [pick up cube, put cube in box]}
  put brick on block: {name: stack brick again, actions: [pick up brick, put brick on block]}
# what the simulator can do to the scene during a run
perturbations: [remove_object, push_arm, offset_next_grasp, drop_held, knock_over]
# monitoring scenarios, one per skill family at least: perturbations fired at a phase tick of an action,
# and the outcome the monitor must reach
scenarios:
  - name: nominal
    description: the tabletop task without disturbance
    expected: {task_result: finished}
  - name: pour_push_spill
    description: "a person pushes the arm in the middle of the pour: balls land beside the bowl"
    triggers:
      - {perturbation: push_arm, params: {force: [0.0, -45.0, 0.0], ticks: 10}, action: pour balls into bowl, phase: core, tick: 6}
    expected:
      anomalies: [[pour balls into bowl, post]]
      decision: set cup down
      next_action: place cup on table
      task_result: finished_with_recovery
  - name: cup_drop_carrying
    description: "the cup slips out of the hand as it is carried to its place: re-grasp it, then place it"
    triggers:
      - {perturbation: drop_held, action: place cup on table, phase: pre, tick: 4}
    expected:
      anomalies: [[place cup on table, pre]]
      decision: redo pick up cup
      next_action: pick up cup
      task_result: finished_with_recovery
  - name: push_held_back
    description: "a person holds the arm back during the push: the block stops short of the mark, push again"
    triggers:
      - {perturbation: push_arm, params: {force: [-40.0, 0.0, 0.0], ticks: 12}, action: push block to mark, phase: core, tick: 4}
    expected:
      anomalies: [[push block to mark, post]]
      decision: push again
      next_action: push block to mark
      task_result: finished_with_recovery
  - name: cube_beside_box
    description: "a person pushes the arm as it lowers the cube: it lands beside the box, put it in again"
    triggers:
      - {perturbation: push_arm, params: {force: [-60.0, 0.0, 0.0], ticks: 10}, action: put cube in box, phase: core, tick: 0}
    expected:
      anomalies: [[put cube in box, post]]
      decision: put cube again
      next_action: pick up cube
      task_result: finished_with_recovery
  - name: stack_topples
    description: "a person pushes the arm as it sets the brick down: the brick falls off the block, stack it again"
    triggers:
      - {perturbation: push_arm, params: {force: [30.0, 0.0, 0.0], ticks: 10}, action: put brick on block, phase: core, tick: 0}
    expected:
      anomalies: [[put brick on block, post]]
      decision: stack brick again
      next_action: pick up brick
      task_result: finished_with_recovery
  - name: cube_grasp_fail
    description: "the first cube grasp closes above the cube: re-grasp"
    triggers:
      - {perturbation: offset_next_grasp, params: {offset: [0.0, 0.0, 0.05]}, action: pick up cube, phase: pre, tick: 0}
    expected:
      anomalies: [[pick up cube, post]]
      decision: re-grasp cube
      next_action: pick up cube
      task_result: finished_with_recovery
  - name: block_removed
    description: a person takes the block away before the push
    triggers:
      - {perturbation: remove_object, params: {name: block}, action: push block to mark, phase: pre, tick: 3}
    expected:
      anomalies: [[push block to mark, pre]]
      decision: halt push
      next_action: pick up cube
      task_result: idle
      not_done: [push block to mark, put brick on block]
