# sportcap process --config fit: the default pipeline with every frame in two network windows,
# each fitted to the points and the two blended (stride 0: half the window), for offline analysis:
# the most accurate bodies and the smoothest, at about half the default's frame rate
# (docs/measurements.md has the numbers). Every key not given here is the default's
# (configs/pipeline/default.yaml).
pose:
  stride: 0
