# Paraphrase bank for the tabletop suite (paper, Data augmentation), started with
# `conditionnet data paraphrases --suite src/conditionnet/suites/tabletop.yaml` and extended by hand.
#
# verbs: one entry per action frame. `template` is the canonical wording with object slots {0}, {1};
#   an action sentence is matched against the templates, its objects are read from the slots, and a
#   paraphrase is a random variant template filled with random object variants.
# objects: variants per object name. Names must fit every action the object is in (the cup is picked up,
#   poured from and set down; the block is pushed and stacked on), so no location goes into a name, and
#   no colour (the palette is randomised, and held-out looks change it).
# Variants are checked at training time against the text encoder (cosine to the canonical sentence,
# `data.min_cosine_verb` / `data.min_cosine_object`); the originals are always kept.
name: tabletop
verbs:
  - verb: pick up
    template: "pick up {0}"
    variants:
      - "pick {0} up"
      - "pick up the {0}"
      - "pick the {0} up"
      - "lift {0}"
      - "lift the {0}"
      - "lift up the {0}"
      - "grab {0}"
      - "grab the {0}"
      - "grasp {0}"
      - "grasp the {0}"
      - "take {0}"
      - "take the {0}"
      - "take hold of the {0}"
      - "grip the {0}"
      - "raise the {0}"
      - "get the {0}"
      - "pick up the {0} from the table"
      - "lift the {0} off the table"
      - "grasp and lift the {0}"
      - "grab the {0} and lift it"
  - verb: pour
    template: "pour {0} into {1}"
    variants:
      - "pour the {0} into the {1}"
      - "pour {0} in {1}"
      - "pour the {0} in the {1}"
      - "tip {0} into {1}"
      - "tip the {0} into the {1}"
      - "empty {0} into {1}"
      - "empty the {0} into the {1}"
      - "tip out the {0} into the {1}"
      - "dump the {0} into the {1}"
      - "tip the cup so the {0} fall into the {1}"
      - "pour the {0} out into the {1}"
      - "transfer the {0} into the {1}"
  - verb: place
    template: "place {0} on {1}"
    variants:
      - "place the {0} on the {1}"
      - "put {0} on {1}"
      - "put the {0} on the {1}"
      - "put the {0} down on the {1}"
      - "set {0} on {1}"
      - "set the {0} on the {1}"
      - "set the {0} down on the {1}"
      - "lay the {0} on the {1}"
      - "place the {0} back on the {1}"
      - "put the {0} back on the {1}"
      - "lower the {0} onto the {1}"
      - "stand the {0} on the {1}"
      - "return the {0} to the {1}"
  - verb: push
    template: "push {0} to {1}"
    variants:
      - "push the {0} to the {1}"
      - "push the {0} onto the {1}"
      - "push the {0} up to the {1}"
      - "push the {0} over to the {1}"
      - "shove {0} to {1}"
      - "shove the {0} to the {1}"
      - "slide {0} to {1}"
      - "slide the {0} to the {1}"
      - "slide the {0} onto the {1}"
      - "nudge the {0} to the {1}"
      - "move the {0} to the {1}"
      - "push the {0} along to the {1}"
      - "push the {0} until it is on the {1}"
  - verb: put
    template: "put {0} in {1}"
    variants:
      - "put the {0} in the {1}"
      - "put {0} into {1}"
      - "put the {0} into the {1}"
      - "place {0} in {1}"
      - "place the {0} in the {1}"
      - "place the {0} into the {1}"
      - "drop the {0} into the {1}"
      - "drop the {0} in the {1}"
      - "set the {0} in the {1}"
      - "put the {0} inside the {1}"
      - "place the {0} inside the {1}"
      - "deposit the {0} in the {1}"
      - "lower the {0} into the {1}"
  - verb: put
    template: "put {0} on {1}"
    variants:
      - "put the {0} on the {1}"
      - "put {0} onto {1}"
      - "put the {0} onto the {1}"
      - "place {0} on {1}"
      - "place the {0} on the {1}"
      - "place the {0} on top of the {1}"
      - "put the {0} on top of the {1}"
      - "set the {0} on the {1}"
      - "stack the {0} on the {1}"
      - "stack the {0} onto the {1}"
      - "stack the {0} on top of the {1}"
      - "lay the {0} on the {1}"
      - "lower the {0} onto the {1}"
objects:
  cup:   [mug, beaker, plastic cup, small cup, cup of balls, tumbler, container, vessel, pot]
  balls: [beads, marbles, little balls, small balls, plastic balls, the balls, spheres, pellets,
          balls in the cup, contents of the cup]
  bowl:  [dish, basin, white bowl, large bowl, wide bowl, bowl on the table, salad bowl, mixing bowl]
  table: [tabletop, table top, table surface, surface, work surface, desk, counter, countertop, bench,
          workbench, worktop]
  block: [box-shaped block, square block, wooden block, cuboid, slab, chunk, base block, toy block]
  mark:  [marker, target, target mark, target square, square mark, spot, goal, marked spot,
          target area, goal area]
  cube:  [small cube, dice, toy cube, little cube, wooden cube, square piece]
  box:   [crate, open box, bin, carton, storage box, case]
  brick: [small brick, bar, toy brick, plank, rectangular block, long block, lego brick]
