# Phrasings of the bartending actions written blind for reporting (2026-12-24), after the motion wordings of the
# normaliser bank were written and before any normaliser trained on them was scored: the writer was given only
# the six canonical sentences and a description of the scene, asked for twelve per action (plain rewordings,
# descriptions of the motion or manner, of the end state, and sentences naming a word of another action, at
# least two of each), and saw no bank, no other phrasing file and no model output. Of the 72, the 13 a
# paraphrase bank makes or another phrasing file holds were removed; any new bank variant that made one of them
# was dropped from the bank instead (tests/test_heldout_texts.py checks both). Never used to choose a setting.
#   conditionnet evaluate --run RUN --data DATA --texts configs/texts/blind3_bartending.yaml
pick up bottle:
- Could you lift the juice bottle, please?
- Close your gripper around the bottle and raise it off the surface.
- Fingers around the bottle neck, then lift straight up.
- Squeeze the bottle gently between both fingers and bring it upward a few centimetres.
- I need the bottle in your hand, not sitting on the table.
- 'Goal: bottle held securely in the gripper.'
- Get the bottle up so it's ready for pouring, but don't pour yet.
- Lift the full juice bottle off the tabletop and leave the cup and cloth where they are.
- Please you take bottle in the hand.
- 'bottle: grasp and lift'
pour juice into cup:
- Pour some of the orange juice in the glass, please.
- Would you serve the juice into the empty cup?
- Tip the bottle over the cup until juice flows out.
- Tilt the bottle slowly above the cup, then tip it back upright.
- Rotate your wrist so the bottle's mouth angles down over the cup.
- The cup should end up full of orange juice.
- I want juice in that empty cup.
- Using the bottle you're holding, fill the cup.
- Hold the bottle over the cup and let the juice run in, careful not to spill on the table.
- Please make juice go inside cup.
- 'pour: bottle to cup'
place bottle on table:
- Set the bottle back on the table, please.
- Could you return the juice bottle to the table?
- Lower the bottle until it touches the tabletop, then open your fingers.
- Bring the bottle down gently and let go of it.
- Move the arm down, release grip, bottle stays standing.
- The bottle should be standing upright on the table, out of your hand.
- Now that the cup is full, set the bottle down on the table.
- Done pouring the juice, so put the bottle back down.
- Please you put bottle to table and open hand.
- bottle down, release.
pick up cloth:
- Could you take the folded cloth, please?
- Lower the gripper onto the folded cloth, close it, then lift upward.
- Close the fingers on the cloth edge and bring it up off the surface.
- I want the cloth in your gripper.
- 'End state: cloth held in hand, no longer lying on the table.'
- Get the cloth in hand so you can wipe the table afterwards.
- Take up the cloth that's lying next to the cup.
- Please you take the cloth with fingers.
- 'cloth: grasp, lift'
wipe table:
- Could you wipe down the tabletop, please?
- Move the cloth in small circles over the tabletop.
- Sweep the cloth side to side along the table, pressing lightly.
- The table should be clean and dry, with no juice spills left.
- Make the tabletop spotless.
- Use the cloth you're holding to mop up any spilled juice on the table.
- Wipe the surface around where the cup and the bottle stand.
- Please make table clean with cloth, many strokes.
- surface wipe, quick.
place cloth on table:
- Put the cloth down.
- Set the rag back on the table, please.
- Would you lay the cloth down on the table?
- Lower the cloth onto the tabletop and open your fingers.
- Bring the cloth down and release it.
- Let go of the cloth so it drops flat onto the table.
- The cloth should be lying on the table, not in your hand.
- Finished wiping, so set the cloth down on the table now.
- Drop the cloth on the table next to the bottle.
- Cloth go back on table please, you release it.
