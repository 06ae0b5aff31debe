# Paraphrase bank for the bartending suite (paper, Data augmentation).
#
# verbs: one entry per action frame. `template` is the canonical wording with object slots {0}, {1};
#   an action sentence is matched against the templates, its objects are read from the slots, and a
#   paraphrase is a random variant template filled with random object variants.
# objects: variants per object name.
# Variants are checked at training time against the text encoder (cosine to the canonical sentence,
# thresholds in the training config, `paraphrase.min_cosine_*`); the originals are always kept.
name: bartending
verbs:
  - verb: pick up
    template: "pick up {0}"
    variants:
      - "pick {0} up"
      - "pick up the {0}"
      - "pick the {0} up"
      - "lift {0}"
      - "lift the {0}"
      - "lift up {0}"
      - "lift the {0} up"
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
      - "fetch the {0}"
      - "pick up the {0} from the table"
      - "lift the {0} off the table"
      - "take the {0} in the gripper"
      - "seize the {0}"
  - verb: pour
    template: "pour {0} into {1}"
    variants:
      - "pour {0} in {1}"
      - "pour the {0} into the {1}"
      - "pour some {0} into the {1}"
      - "pour {0} into the {1}"
      - "pour out {0} into the {1}"
      - "pour the {0} in the {1}"
      - "fill {1} with {0}"
      - "fill the {1} with {0}"
      - "fill up the {1} with {0}"
      - "top up the {1} with {0}"
      - "decant {0} into {1}"
      - "decant the {0} into the {1}"
      - "empty {0} into the {1}"
      - "tip the {0} into the {1}"
      - "dispense {0} into the {1}"
      - "transfer {0} into the {1}"
      - "serve {0} into the {1}"
      - "add {0} to the {1}"
      - "put {0} into the {1}"
      - "let the {0} flow into the {1}"
      - "pour a serving of {0} into the {1}"
      - "tilt the bottle to pour {0} into the {1}"
  - verb: place
    template: "place {0} on {1}"
    variants:
      - "put {0} on {1}"
      - "put the {0} on the {1}"
      - "place the {0} on the {1}"
      - "place {0} onto {1}"
      - "place the {0} down on the {1}"
      - "put the {0} onto the {1}"
      - "put the {0} down on the {1}"
      - "put the {0} back on the {1}"
      - "set {0} on {1}"
      - "set the {0} on the {1}"
      - "set the {0} down on the {1}"
      - "lay the {0} on the {1}"
      - "rest the {0} on the {1}"
      - "leave the {0} on the {1}"
      - "deposit the {0} on the {1}"
      - "position the {0} on the {1}"
      - "lower the {0} onto the {1}"
      - "release the {0} on the {1}"
      - "return the {0} to the {1}"
      - "stand the {0} on the {1}"
      - "drop off the {0} on the {1}"
      - "place the {0} back onto the {1}"
  - verb: wipe
    template: "wipe {0} with {1}"
    variants:
      - "wipe the {0} with the {1}"
      - "wipe down the {0} with the {1}"
      - "wipe {0} using {1}"
      - "wipe the {0} using the {1}"
      - "clean {0} with {1}"
      - "clean the {0} with the {1}"
      - "clean the {0} using the {1}"
      - "wipe the {0} clean with the {1}"
      - "mop the {0} with the {1}"
      - "scrub the {0} with the {1}"
      - "wipe off the {0} with the {1}"
      - "clean off the {0} with the {1}"
      - "dry the {0} with the {1}"
      - "polish the {0} with the {1}"
      - "rub the {0} clean with the {1}"
      - "use the {1} to wipe the {0}"
      - "use the {1} to clean the {0}"
      - "wipe over the {0} with the {1}"
      - "give the {0} a wipe with the {1}"
      - "sponge the {0} with the {1}"
      - "swab the {0} with the {1}"
  - verb: wipe
    template: "wipe {0}"
    variants:
      - "wipe the {0}"
      - "wipe down {0}"
      - "wipe down the {0}"
      - "wipe {0} clean"
      - "wipe the {0} clean"
      - "wipe off the {0}"
      - "wipe over the {0}"
      - "clean {0}"
      - "clean the {0}"
      - "clean off the {0}"
      - "clean up the {0}"
      - "mop {0}"
      - "mop the {0}"
      - "mop up the {0}"
      - "scrub the {0}"
      - "dry the {0}"
      - "polish the {0}"
      - "rub the {0} clean"
      - "swab the {0}"
      - "sponge the {0}"
      - "give the {0} a wipe"
      - "wipe the surface of the {0}"
objects:
  bottle: [juice bottle, glass bottle, plastic bottle, bottle of juice, drink bottle, drinks bottle,
           beverage bottle, flask, carafe, decanter, jug, pitcher, flagon, canteen, vessel, container,
           juice container, small bottle, tall bottle, liquid bottle, green bottle]
  juice:  [fruit juice, orange juice, apple juice, fresh juice, juice drink, fruit drink, drink, beverage,
           liquid, nectar, squash, cordial, soft drink, refreshment, fruit squash, juice liquid, some juice,
           the juice, the drink, the liquid, the beverage]
  cup:    [mug, glass, tumbler, beaker, drinking cup, drinking glass, plastic cup, paper cup, coffee cup,
           tea cup, goblet, chalice, small cup, empty cup, beverage cup, drink cup, cup on the table,
           container, vessel, tumbler glass, juice glass]
  table:  [tabletop, table top, table surface, surface, work surface, desk, counter, countertop, bar,
           bar counter, bench, workbench, dining table, kitchen table, wooden table, board, platform,
           tabletop surface, the surface, work table, bar top]
  cloth:  [rag, towel, napkin, dishcloth, cleaning cloth, wiping cloth, tea towel, duster, washcloth,
           dish towel, microfiber cloth, piece of cloth, cleaning rag, kitchen towel, dust cloth, bar towel,
           fabric, sponge cloth, wipe, cleaning towel, cotton cloth]
