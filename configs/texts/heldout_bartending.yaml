# Phrasings of the bartending actions written for measuring robustness to wording, and kept out of training:
# none of them is a sentence the paraphrase bank (suites/paraphrases/bartending.yaml) can generate.
#   conditionnet evaluate --run RUN --data DATA --texts configs/texts/heldout_bartending.yaml
# Some name a word tied to another action on purpose (the juice while lifting the bottle, "empty" for a
# pour): the weak spot a text encoder has.
pick up bottle:
  - hoist the bottle off the counter
  - get hold of the bottle
  - pick the juice bottle off the table
  - raise the bottle with the juice in it
pour juice into cup:
  - let some juice run into the cup
  - fill the glass from the bottle
  - pour the bottle out over the mug
  - get juice into the cup
place bottle on table:
  - stand the bottle back on the counter
  - set down the juice bottle
  - let go of the bottle on the table
  - put the bottle back down
pick up cloth:
  - pick the rag up from the table
  - take the cleaning cloth in hand
  - lift up the napkin
  - get hold of the towel
wipe table:
  - wipe the stains off the table
  - get the table clean
  - wipe away the dirt on the table
  - remove the spots from the table
place cloth on table:
  - lay the rag back on the table
  - drop the cloth onto the table
  - leave the napkin lying on the counter
  - put the towel down
