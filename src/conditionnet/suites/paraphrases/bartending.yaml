# Paraphrase bank for the bartending suite (paper, Data augmentation).
#
# verbs: one entry per action frame. `template` is the canonical wording with object slots {0}, {1};
#   an action sentence is matched against the templates, its objects are read from the slots, and a
#   paraphrase is a random variant template filled with random object variants.
# objects: variants per object name.
# Variants are checked at training time against the text encoder (cosine to the canonical sentence,
# thresholds `data.min_cosine_verb` / `data.min_cosine_object` of the training config); the originals are kept.
# Variants cover the wordings a user may type: synonyms and verb-particle forms, the motion of the skill,
# the location, object-first and passive requests. The held-out phrasings in configs/texts/ are for measuring
# robustness to unseen wording: no variant may produce one of them (tests/test_heldout_texts.py).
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
      # less common verbs and verb-particle forms
      - "pick the {0} up off the table"
      - "pick the {0} off the counter"
      - "scoop up the {0}"
      - "scoop the {0} up"
      - "heave up the {0}"
      - "heave the {0} up"
      - "elevate the {0}"
      - "hoist the {0}"
      - "hoist up the {0}"
      - "raise up the {0}"
      - "raise the {0} up"
      - "grab hold of the {0}"
      - "take up the {0}"
      - "snatch up the {0}"
      - "pluck up the {0}"
      - "retrieve the {0}"
      - "collect the {0}"
      # grasp-then-lift descriptions of the same skill
      - "grasp and lift the {0}"
      - "grab the {0} and lift it"
      - "grasp the {0} and raise it"
      - "reach for the {0} and lift it"
      - "close the gripper on the {0} and pick it up"
      - "get a grip on the {0} and lift it"
      - "grip the {0} securely and pick it up"
      - "lift the {0} into the air"
      - "pick the {0} up clear of the table"
      # where it is picked from
      - "pick up the {0} from the counter"
      - "lift the {0} off the counter"
      - "take the {0} off the table"
      - "grab the {0} from the table"
      - "lift the {0} from the surface"
      - "pick up the {0} from the bar top"
      - "lift the {0} up from the table"
      # object first, passive and indirect requests
      - "the {0}: pick it up"
      - "the {0}, pick it up"
      - "the {0} - lift it up"
      - "the {0} needs to be picked up"
      - "the {0} should be picked up off the table"
      - "have the robot pick up the {0}"
      - "have the robot lift the {0}"
      - "have the arm grab the {0}"
      - "go pick up the {0}"
      - "go and grab the {0}"
      - "please pick up the {0}"
      - "can you pick up the {0}"
      - "now pick up the {0}"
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
      # less common verbs and verb-particle forms
      - "pour the {0} from the bottle into the {1}"
      - "pour {0} from the bottle into the {1}"
      - "pour out some {0} into the {1}"
      - "pour some of the {0} into the {1}"
      - "pour the {0} out into the {1}"
      - "pour the {1} some {0}"
      - "pour the {1} full of {0}"
      - "pour {0} until the {1} is full"
      - "fill the {1} up with {0}"
      - "fill the {1} with some {0}"
      - "fill the {1} with the {0} from the bottle"
      - "top off the {1} with {0}"
      - "tip some {0} into the {1}"
      - "empty some {0} into the {1}"
      - "decant some {0} into the {1}"
      - "dispense the {0} into the {1}"
      - "transfer the {0} from the bottle to the {1}"
      - "get the {0} into the {1}"
      - "get some {0} into the {1}"
      - "put some {0} in the {1}"
      - "add some {0} to the {1}"
      - "serve the {0} in the {1}"
      - "serve some {0} into the {1}"
      - "give the {1} some {0}"
      # the tilting motion of the skill
      - "tip the bottle and pour {0} into the {1}"
      - "tilt the bottle over the {1} and pour the {0}"
      - "tilt the bottle so the {0} runs into the {1}"
      - "over the {1}, tilt the bottle and pour the {0}"
      # where the cup stands
      - "pour the {0} into the {1} on the table"
      - "pour {0} into the {1} on the counter"
      # destination first, passive and indirect requests
      - "into the {1}, pour the {0}"
      - "into the {1}, pour some {0}"
      - "with the {0}, fill the {1}"
      - "the {1}: fill it with {0}"
      - "the {1} should be filled with {0}"
      - "the {1} gets filled with {0}"
      - "the {0} goes into the {1}"
      - "the {0} needs to be poured into the {1}"
      - "have the {0} poured into the {1}"
      - "have the robot pour the {0} into the {1}"
      - "have the robot fill the {1} with {0}"
      - "{0} into the {1}, please"
      - "please pour the {0} into the {1}"
      - "can you pour {0} into the {1}"
      - "now pour the {0} into the {1}"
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
      # less common verbs and verb-particle forms
      - "set down the {0} on the {1}"
      - "put down the {0} on the {1}"
      - "lay down the {0} on the {1}"
      - "put the {0} down onto the {1}"
      - "place the {0} back down on the {1}"
      - "set the {0} back down on the {1}"
      - "set the {0} back on the {1}"
      - "set the {0} onto the {1}"
      - "set the {0} upon the {1}"
      - "place the {0} atop the {1}"
      - "rest the {0} on top of the {1}"
      - "rest the {0} down on the {1}"
      - "lower the {0} down onto the {1}"
      - "release the {0} onto the {1}"
      - "deposit the {0} onto the {1}"
      - "park the {0} on the {1}"
      - "settle the {0} on the {1}"
      - "bring the {0} down onto the {1}"
      - "bring the {0} back down to the {1}"
      - "return the {0} to its place on the {1}"
      - "put the {0} back where it was on the {1}"
      - "put the {0} away on the {1}"
      - "unload the {0} onto the {1}"
      - "gently place the {0} on the {1}"
      - "carefully set the {0} down on the {1}"
      - "set the {0} down gently on the {1}"
      # the lower-and-release motion of the skill
      - "lower the {0} to the {1} and let go"
      - "lower the {0} onto the {1} and release it"
      - "release the {0} so it rests on the {1}"
      - "place the {0} on the {1} and let go"
      # without the destination (the table is where things are put down in this task)
      - "set the {0} down"
      - "place the {0} down"
      # destination first, passive and indirect requests
      - "on the {1}, place the {0}"
      - "onto the {1}, set the {0} down"
      - "on the {1}, put the {0} down"
      - "the {0} goes on the {1}"
      - "the {0} goes back on the {1}"
      - "the {0}: put it down on the {1}"
      - "the {0}, set it on the {1}"
      - "the {0} should be placed on the {1}"
      - "the {0} needs to go back on the {1}"
      - "have the {0} placed on the {1}"
      - "have the robot put the {0} on the {1}"
      - "have the robot set the {0} down on the {1}"
      - "get the {0} onto the {1}"
      - "please put the {0} on the {1}"
      - "can you set the {0} on the {1}"
      - "now place the {0} on the {1}"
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
      # less common verbs and verb-particle forms
      - "wipe the {0} down with the {1}"
      - "wipe the {0} off with the {1}"
      - "wipe the {0} dry with the {1}"
      - "wipe across the {0} with the {1}"
      - "scrub down the {0} with the {1}"
      - "scrub the {0} clean with the {1}"
      - "mop down the {0} with the {1}"
      - "clean up the {0} with the {1}"
      - "clean down the {0} with the {1}"
      - "rub down the {0} with the {1}"
      - "buff the {0} with the {1}"
      - "dry off the {0} with the {1}"
      - "scour the {0} with the {1}"
      - "give the {0} a clean with the {1}"
      - "give the {0} a good wipe with the {1}"
      - "get the {0} clean with the {1}"
      # what is wiped off the surface
      - "wipe the spill off the {0} with the {1}"
      - "clean the spill off the {0} with the {1}"
      - "clear the mess off the {0} with the {1}"
      - "wipe up the spill on the {0} with the {1}"
      - "mop up the spill on the {0} with the {1}"
      - "wipe the juice off the {0} with the {1}"
      - "wipe the top of the {0} with the {1}"
      # the cloth as the subject of the motion
      - "run the {1} over the {0}"
      - "rub the {1} over the {0}"
      - "drag the {1} across the {0}"
      - "sweep the {1} across the {0}"
      - "swipe the {1} across the {0}"
      - "move the {1} back and forth over the {0}"
      - "use the {1} to scrub the {0}"
      - "use the {1} to mop the {0}"
      - "use the {1} to wipe down the {0}"
      # tool first, passive and indirect requests
      - "with the {1}, wipe the {0}"
      - "with the {1}, clean the {0}"
      - "using the {1}, wipe down the {0}"
      - "the {0}: wipe it with the {1}"
      - "the {0} should be wiped with the {1}"
      - "the {0} needs wiping with the {1}"
      - "have the {0} wiped with the {1}"
      - "have the robot wipe the {0} with the {1}"
      - "please wipe the {0} with the {1}"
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
      # less common verbs and verb-particle forms
      - "wipe the {0} down"
      - "wipe the {0} off"
      - "wipe the {0} dry"
      - "wipe across the {0}"
      - "wipe all over the {0}"
      - "wipe the top of the {0}"
      - "clean the {0} off"
      - "clean down the {0}"
      - "clean the top of the {0}"
      - "scrub down the {0}"
      - "scrub the {0} clean"
      - "scrub the {0} down"
      - "mop off the {0}"
      - "mop the {0} dry"
      - "mop the {0} clean"
      - "rub down the {0}"
      - "buff the {0}"
      - "dry off the {0}"
      - "scour the {0} clean"
      - "cleanse the {0}"
      - "give the {0} a clean"
      - "give the {0} a good wipe"
      - "give the {0} a wipe down"
      - "give the {0} a scrub"
      # what is wiped off the surface (in this task: spilled juice)
      - "wipe the spill off the {0}"
      - "wipe up the spill on the {0}"
      - "clean the spill off the {0}"
      - "clean up the spill on the {0}"
      - "mop up the spill on the {0}"
      - "clear the mess off the {0}"
      - "clean up the mess on the {0}"
      - "wipe the juice off the {0}"
      - "remove the spill from the {0}"
      # naming the cloth the skill wipes with
      - "wipe the {0} with the cloth"
      - "wipe the {0} with the rag"
      - "clean the {0} with the cloth"
      - "use the cloth to wipe the {0}"
      - "use the rag to clean the {0}"
      - "run the cloth over the {0}"
      - "rub the cloth over the {0}"
      - "sweep the cloth across the {0}"
      - "drag the cloth across the {0} to wipe it"
      - "wipe the cloth back and forth over the {0}"
      - "wipe back and forth across the {0}"
      # object first, passive and indirect requests
      - "the {0}: wipe it"
      - "the {0}: wipe it down"
      - "the {0}, give it a wipe"
      - "the {0} needs wiping"
      - "the {0} needs a wipe"
      - "the {0} needs to be cleaned"
      - "the {0} should be wiped clean"
      - "have the {0} wiped"
      - "have the robot wipe the {0}"
      - "have the robot clean the {0}"
      - "please wipe the {0}"
      - "can you wipe the {0}"
      - "now wipe the {0}"
      - "make the {0} clean"
objects:
  # Names a user could give each object: synonyms, material and make, and descriptions by contents or role
  # ("the bottle with the juice", "the cloth for wiping"). Names must fit every action the object is in
  # (bottle and cloth are both picked up and put down), so no location goes into a name.
  bottle: [juice bottle, glass bottle, plastic bottle, bottle of juice, drink bottle, drinks bottle,
           beverage bottle, flask, carafe, decanter, jug, pitcher, flagon, canteen, vessel, container,
           juice container, small bottle, tall bottle, liquid bottle, green bottle,
           drink, bottled juice, bottle with juice, bottle with the juice, bottle holding the juice,
           bottle full of juice, full bottle, juice-filled bottle, bottle of orange juice,
           orange juice bottle, fruit juice bottle, bottle of fruit juice, juice jug, juice flask,
           beverage container, drinks container, drink container, serving bottle, pouring bottle,
           glass juice bottle, long-necked bottle, bottle of drink]
  juice:  [fruit juice, orange juice, apple juice, fresh juice, juice drink, fruit drink, drink, beverage,
           liquid, nectar, squash, cordial, soft drink, refreshment, fruit squash, juice liquid, some juice,
           the juice, the drink, the liquid, the beverage,
           OJ, orange drink, apple drink, fruit punch, juice from the bottle, drink from the bottle,
           liquid from the bottle, contents of the bottle, "bottle's contents", juice in the bottle,
           drink in the bottle, liquid in the bottle, bottled juice, some of the juice, a splash of juice,
           a little juice, a portion of juice, grape juice, pineapple juice, cranberry juice, mango juice,
           citrus juice, juice beverage, fruit beverage, cold juice, chilled juice, freshly squeezed juice,
           pressed juice]
  cup:    [mug, glass, tumbler, beaker, drinking cup, drinking glass, plastic cup, paper cup, coffee cup,
           tea cup, goblet, chalice, small cup, empty cup, beverage cup, drink cup, cup on the table,
           container, vessel, tumbler glass, juice glass,
           empty glass, empty mug, empty tumbler, glass tumbler, drinking vessel, juice cup, juice tumbler,
           serving glass, highball glass, highball, rocks glass, cocktail glass, pint glass, water glass,
           plastic tumbler, plastic glass, coffee mug, tea mug, teacup, cup for the juice,
           glass for the juice, receiving cup, cup to fill, glass to fill, clean glass, clear glass,
           small glass, short glass, tall glass, beverage glass, drinks glass]
  table:  [tabletop, table top, table surface, surface, work surface, desk, counter, countertop, bar,
           bar counter, bench, workbench, dining table, kitchen table, wooden table, board, platform,
           tabletop surface, the surface, work table, bar top,
           counter top, kitchen counter, kitchen countertop, worktop, work top, bar surface, counter surface,
           serving counter, serving table, bar table, wooden surface, wooden counter, prep counter,
           side table, benchtop, bench top, kitchen bench, counter area, table area, serving surface,
           flat surface, coffee table, bistro table, bar top surface]
  cloth:  [rag, towel, napkin, dishcloth, cleaning cloth, wiping cloth, tea towel, duster, washcloth,
           dish towel, microfiber cloth, piece of cloth, cleaning rag, kitchen towel, dust cloth, bar towel,
           fabric, sponge cloth, wipe, cleaning towel, cotton cloth,
           sponge towel, cleaning sponge cloth, bar cloth, dish cloth, wash rag, hand towel, paper towel,
           shop towel, terry cloth, flannel cloth, face cloth, polishing cloth, dust rag, wiping rag,
           wipe cloth, cleaning wipe, chamois cloth, microfibre cloth, absorbent cloth, cloth for cleaning,
           cloth for wiping, rag for cleaning, towel for wiping, spill cloth, folded cloth, folded towel,
           cloth napkin, scrubbing cloth, soft cloth, cotton rag]
