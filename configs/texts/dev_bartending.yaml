# Phrasings of the bartending actions for development: choosing text settings (a normaliser's training,
# snapping) is done on these, never on the held-out files beside them (heldout_, bank_holdout_, fresh_), which
# are only for reporting. Written blind (2026-12-24) from the six canonical sentences and a description of the
# scene, with at least four per action naming a word of another action; the 15 of 84 that the paraphrase bank
# generates or that a held-out file holds were removed (tests/test_heldout_texts.py checks).
#   conditionnet evaluate --run RUN --data DATA --texts configs/texts/dev_bartending.yaml
pick up bottle:
- Could you please lift the juice bottle off the table?
- take hold of the bottle with your gripper
- the bottle should end up in the gripper
- bottle -> gripper
- close your fingers around the bottle and raise it
- hold the bottle up, don't pour yet
- first, go get that bottle next to the empty cup
- I need you to raise the bottle from the bar top
- robot, snag the bottle
- Please go ahead and lift up the bottle of juice so it's in your hand.
- get the bottle into your grip and off the counter
pour juice into cup:
- Would you pour me a glass of juice, please?
- tip the bottle over the mug
- the cup should end up full of juice
- juice -> cup
- tilt the bottle so the juice flows into the cup
- serve the juice into the glass without spilling on the table
- pour some juice, keep holding the bottle afterward
- empty some of the bottle into the cup, don't put it down
- top up the mug
- angle the bottle over the cup and let it pour
- Now that you're holding the bottle, please fill up the cup.
place bottle on table:
- put the bottle down
- Please set the bottle back on the table.
- the bottle should end up standing on the table
- bottle -> table
- lower the bottle and open your gripper
- done pouring, put the bottle down next to the cup
- return the bottle to the table so your hand is free for the cloth
- let go of the bottle on the tabletop
- park the bottle
- set the bottle back down beside the glass
- Could you put the juice bottle back where it was on the table?
- bottle down, gently, don't knock over the cup
pick up cloth:
- Please pick the cleaning cloth up off the table.
- take the towel in your gripper
- the cloth should end up in your hand
- cloth -> gripper
- get the rag so you can clean up the spilled juice
- there's juice on the table, grab the towel
- pinch the cloth between your fingers and raise it
- go get the cloth lying next to the cup
- Could you grab the towel for me?
- snag the cleaning rag off the bar
- hold up the cloth, don't start wiping yet
wipe table:
- Please wipe up the spill.
- mop up the juice on the counter
- the table should end up clean and dry
- rub the cloth over the spill
- clean up the spilled juice with the rag
- swipe the cloth back and forth over the table
- get rid of the sticky mess on the table
- Could you clean up that puddle next to the cup?
- table dirty, clean it
- Use the cloth you're holding to wipe away the juice.
place cloth on table:
- put the rag down
- Please set the cloth back on the table.
- drop the towel onto the counter
- the cloth should end up lying on the table
- cloth -> table
- done wiping, lay the cloth down
- release the rag now that the spill is gone
- put the cleaning cloth back next to the bottle
- let go of the towel on the tabletop
- lower the cloth and open your fingers
- Could you leave the rag on the bar, please?
- set the towel down away from the juice cup
- return the cloth to its spot on the table
- cloth down
