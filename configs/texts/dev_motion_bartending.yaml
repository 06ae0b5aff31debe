# Phrasings of the bartending actions that describe the motion or manner (strokes, back and forth, circles,
# tilting, lowering, letting go) for development, beside dev_bartending.yaml: text settings are chosen on these,
# never on the reporting files. Written blind (2026-12-24) from the six canonical sentences and a description of
# the scene, ten per action with at least three naming a word of another action; the 1 of 60 that a
# paraphrase bank makes were removed (tests/test_heldout_texts.py checks).
#   conditionnet evaluate --run RUN --data DATA --texts configs/texts/dev_motion_bartending.yaml
pick up bottle:
- Close your fingers around the bottle and lift it off the table.
- Grip the juice bottle firmly and raise it straight up.
- Please wrap the gripper around the bottle and slowly raise it a few inches.
- grab bottle, raise up slow
- Could you grasp the bottle by its neck and bring it up off the surface?
- Reach over past the cloth, close the gripper on the bottle and lift.
- 'Bottle: fingers closed, lifted clear of table, held upright.'
- Get the juice bottle into your hand and lift it upright, the cup can wait.
- Please you take bottle with fingers and make it go up from table.
- Carefully raise the bottle off the tabletop without tilting it.
pour juice into cup:
- Tilt the bottle slowly over the cup until the juice flows in.
- Tip the bottle so orange juice streams into the empty cup.
- Angle the bottle down above the cup and let the juice run out.
- Could you gently tip the juice over the rim of the cup and fill it?
- Slowly tilt, stream into cup, stop before it overflows.
- Tip it carefully, don't splash the table, just fill the cup.
- Rotate your wrist so the bottle neck points into the cup and the juice comes out.
- Please make juice go from bottle into cup by tipping it, slowly.
- Fill the cup with juice by tilting the bottle, and keep the cloth dry.
- 'End state: the cup is full of orange juice tipped out of the bottle.'
place bottle on table:
- Lower the bottle down and set it upright on the table.
- Gently put the bottle down on the surface and open your fingers.
- Bring the bottle down until it touches the table, then let go.
- Set the juice bottle down standing, and release your grip.
- Could you lower the bottle next to the cup and release it?
- bottle down on table, upright, fingers open
- Slowly set down the bottle beside the folded cloth and let it go.
- Please put bottle back on table softly, no knocking over.
- Return the bottle to rest on the tabletop, standing straight, gripper empty.
- Done pouring? Now lower the bottle back down and let it stand there.
pick up cloth:
- Pinch the folded cloth between your fingers and lift it up.
- Grab the cloth off the table and raise it.
- Close the gripper on the cloth and bring it up into the air.
- Could you gently lift the folded rag off the tabletop?
- 'cloth: grasp, lift, hold'
- Reach past the bottle, grip the towel and raise it off the table.
- Lift the cloth up from the table so you are holding it, don't wipe yet.
- Please you grab the towel with fingers and take it up from table.
- Squeeze the edge of the cloth in your gripper and raise it away from the surface.
- Lift the cloth from beside the juice cup, slowly, keeping it folded.
wipe table:
- Sweep the cloth side to side over the tabletop to clean it.
- Move the cloth in small circles on the table until it's clean.
- Could you clean up the spilled juice by stroking the cloth over it?
- Back and forth, back and forth, press the rag on the table.
- Please run the cloth around the bottle and cup in long cleaning strokes.
- Scrub the table with the cloth, pressing down, covering every spot.
- Drag the cloth over the counter in overlapping passes until no drops are left.
- Make table clean by moving cloth round and round, please.
- Leave the table spotless by sweeping the cloth along it.
place cloth on table:
- Lower the cloth down onto the table and open your fingers.
- Set the rag down flat on the surface and let go of it.
- Put the towel back down on the tabletop and release it.
- Drop the cloth gently onto the table, gripper open.
- Could you lay the cloth down beside the bottle and release your grip?
- Finished wiping, so bring the cloth down and leave it lying on the table.
- cloth down, fingers open, done
- Please you put the cloth on table and not hold it anymore.
- Lay the cloth next to the juice cup and let it go softly.
- Release the cloth so it rests on the table, away from the wet spot.
