# Phrasings of the bartending actions written blind, for measuring robustness to wording (2026-12-23): the
# writer was given only the six canonical sentences and a description of the scene (a robot bartender, a
# bottle of juice, a cup and a cleaning cloth on a table), and saw no paraphrase bank, no other phrasing file
# and no model output. 12 were written per action; the 18 of the 72 that the suite's paraphrase bank
# (suites/paraphrases/bartending.yaml) generates, ignoring case and final punctuation, were removed, so none
# of those left is a sentence any training run embeds. Never used to choose a setting.
#   conditionnet evaluate --run RUN --data DATA --texts configs/texts/fresh_bartending.yaml
pick up bottle:
  - "Please take hold of the bottle of juice."
  - "robot, grasp the bottle"
  - "Reach for the juice bottle and raise it from the tabletop."
  - "The bottle should be picked up by the gripper."
  - "Take the bottle in your hand."
  - "Could you pick the bottle up for me, please?"
  - "close gripper on bottle and lift"
  - "Seize the glass bottle containing juice and hold it up."
  - "First, get hold of the juice bottle."
  - "You take bottle from table now."
pour juice into cup:
  - "Tip the bottle so the juice flows into the cup."
  - "Please pour some juice into the cup for the guest."
  - "Serve the juice by pouring it into the cup."
  - "The cup is to be filled with juice from the bottle."
  - "tilt bottle over cup"
  - "Could you pour me a cup of juice?"
  - "Empty some of the juice into the cup standing on the table."
  - "pour the juice in the cup pls"
  - "Angle the bottle over the cup and let the juice run in."
  - "Juice goes into cup now."
place bottle on table:
  - "set the bottle back down"
  - "Please lower the bottle and leave it standing on the table."
  - "release bottle onto table"
  - "Stand the bottle upright on the table again."
  - "The bottle should be put back on the table."
  - "Could you rest the juice bottle on the table, please?"
  - "Lower the bottle gently until it sits on the table, then let go."
  - "put bottle on table and open gripper"
  - "You put bottle back to table."
pick up cloth:
  - "Please take hold of the cloth lying on the table."
  - "Reach over and pick up the blue cleaning rag."
  - "Could you take the cleaning cloth into your hand?"
  - "Take the wiping cloth in your gripper so it is ready for cleaning."
  - "Collect the folded cleaning towel from the tabletop."
  - "Pick up the dishcloth, please."
  - "Take cloth from table in hand."
wipe table:
  - "Please give the table a wipe."
  - "Rub the cloth across the table surface to clean it."
  - "Could you wipe the spills off the table?"
  - "Move the cloth back and forth over the table until it is clean."
  - "Mop up the juice spilled on the table."
  - "wipe the surface of the table in circular motions"
  - "Polish the tabletop with the rag."
  - "You make table clean with cloth."
place cloth on table:
  - "set the rag back down"
  - "Lay the cleaning cloth flat on the table."
  - "Please leave the cloth on the table."
  - "release cloth onto table"
  - "The cloth should be put back on the table."
  - "Could you drop the cloth onto the table, please?"
  - "Lower the cloth onto the table surface and let go of it."
  - "Once the cleaning is finished, put the cloth back down on the table."
  - "put cloth on table, open gripper"
  - "Cloth put on table now."
