# Phrasings of the bartending actions written for measuring robustness to wording only. They are kept out of
# training: none of them is a sentence the paraphrase bank (src/conditionnet/suites/paraphrases/bartending.yaml)
# can produce for its action, which tests/test_heldout_texts.py checks, so a score on them is a score on
# unseen wording. Keep them out of the bank when it is extended.
#
#   conditionnet evaluate --run RUN [--data DATA] --texts configs/texts/bank_holdout_bartending.yaml
#
# action (canonical text) -> sentences scored in its place.
pick up bottle:
  - raise the bottle of juice so it clears the table
  - could you get the bottle up off the counter
  - wrap the fingers around the juice bottle and lift it
  - bottle first, grab it and bring it up
pour juice into cup:
  - fill that glass up from the bottle
  - tilt the juice bottle over the mug until juice runs in
  - get some of that juice into the glass
  - the cup is empty, pour some juice in it
place bottle on table:
  - stand the juice bottle back up on the counter
  - put that bottle back down where it was
  - done pouring, set the bottle back onto the bar top
  - lower the bottle of juice until it sits on the table, then let go
pick up cloth:
  - grab that rag off the counter
  - lift the towel so you can clean with it
  - take the wiping cloth up in the gripper
  - get hold of the cleaning cloth and raise it off the table
wipe table:
  - wipe away the spilled juice on the counter
  - run the rag back and forth across the table
  - make the tabletop clean again
  - soak up the juice that spilled on the bar
place cloth on table:
  - lay the rag back down on the table
  - done wiping, put the towel down on the counter
  - let go of the cloth so it lies on the table
  - set that cleaning rag back onto the tabletop
