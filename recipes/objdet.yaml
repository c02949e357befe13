# The shipped tool detector `objdet` (objdet v6; docs/HISTORY.md "objdet v6", docs/OBJECTS.md): objdet v5's
# weights (v4 fine-tuned on cell frames with tools cut by the frame's edge) exported averaged over the eight
# symmetries of the input, v4's per-class no-false-found thresholds chosen on the cell frames of validation tool
# scenes 50000-50599, checked on the fresh validation scenes 50600-51199, and the held-out cell-frame figures.
# Run: grasp recipe run recipes/objdet.yaml   (about 15 min on 2 cores; docs/RECIPES.md)
name: objdet
model: objdet
version: 6
parent: models/checkpoints/objdet-v6.pt   # v5's weights (v6 averages them; its parent objdet-v4.pt is kept)
stages:
  export:
    symmetries: all
  choose:
    # validation tool scenes (sim.defaults.VALIDATION_TOOL_SCENE_START): thresholds on the first half,
    # recall and absent tools found on the second
    start: 50000
    scenes: 600
    smoke: {scenes: 30}   # enough frames that every class has an absent request
  evaluate:
    start: 100000   # held-out tool scenes (sim.defaults.HELDOUT_TOOL_SCENE_START)
    scenes: 200
    smoke: {scenes: 30}
  ship:
    role: detector
    alias: objdet
    checkpoint: false   # the checkpoint stays models/checkpoints/objdet-v6.pt
