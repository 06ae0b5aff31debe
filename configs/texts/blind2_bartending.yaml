# Phrasings of the bartending actions written blind for reporting (2026-12-24), after the normaliser bank
# (suites/paraphrases/bartending_normaliser.yaml) was written and before any normaliser trained on it was
# scored: the writer was given only the six canonical sentences and a description of the scene, asked for ten
# per action with at least three naming a word of another action, and saw no bank, no other phrasing file and
# no model output. Of the 60, the 10 the suite's bank generates or another phrasing file holds were removed;
# any normaliser-bank variant that made one of them was dropped from that bank instead (tests/test_heldout_texts.py
# checks both). Never used to choose a setting.
#   conditionnet evaluate --run RUN --data DATA --texts configs/texts/blind2_bartending.yaml
pick up bottle:
- Pick up the juice bottle, but don't pour anything yet.
- you take bottle please
- Take the bottle of juice that is standing next to the cup.
- I want the bottle in your gripper.
- Can you lift the bottle up?
- Close your gripper around the neck of the bottle and raise it a few centimetres.
- Robot, get the juice in hand.
- Leave the cloth where it is and just grab the bottle.
pour juice into cup:
- fill the cup
- Pour some juice in the glass, please.
- I want the mug full of juice.
- Tilt the bottle over the cup until the juice flows in.
- Could you serve the juice into the cup?
- Pour the juice carefully so nothing spills on the table.
- Now that you're holding the bottle, empty some of it into the cup.
- juice in cup pls
- Top up the mug with juice, no need to wipe anything yet.
- 'Give me a drink: pour it into the glass.'
place bottle on table:
- Set the juice bottle back on the table, please.
- You're done pouring, so place the bottle back on the counter.
- Lower the bottle onto the bar and let go of it.
- Can you put the bottle back where it was?
- Return the bottle to the table next to the cup.
- I want the bottle standing on the table again.
- bottle down on table now
- Release the bottle on the table so your gripper is free for the cloth later.
- Please put down the juice bottle gently, don't knock over the glass.
pick up cloth:
- Pick up the towel, please.
- Take the cloth in your gripper; the bottle can stay where it is.
- I need you to be holding the rag now.
- Get the napkin lying beside the cup.
- Grasp the cleaning cloth and raise it, but don't start wiping yet.
- Would you mind picking up the dishcloth?
- Reach over and grab the wiping cloth near the juice.
wipe table:
- Clean the table with the cloth, please.
- Wipe up the juice that spilled on the bar.
- Move the rag back and forth over the table surface.
- Can you give the table a quick wipe?
- I want the table clean and dry.
- Mop up the spill near the cup.
- wipe down surface pls
- Use the cloth you're holding to scrub the tabletop where the bottle was standing.
- Could you polish the bar top with that towel?
place cloth on table:
- Place the cloth back on the table, please.
- Drop the towel on the counter.
- You're finished wiping, so set the cloth down.
- Lay the cloth on the table next to the bottle.
- I want the cloth lying on the table again.
- Can you put the cloth back where you found it?
- Put the cloth down somewhere away from the cup so it doesn't get wet with juice.
