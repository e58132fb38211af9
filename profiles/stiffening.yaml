# Textiles that stiffen (issue 60; studies/sim_stiffening_stable): the default's 20 textiles k = 20, 25, ..., 115,
# each a crimped cloth (sim/mesh.py) whose crimp and spring damping come from Halton points (sim/dataset.textile_specs),
# with the settings that made every crimped fit of the real knits finish its episode. Table I across n_EC runs on them
# (all five variants). Values not listed here are params.yaml's (the default profile).
#
# The sampling range is a stated prior, not a fit: crimp over [0, 1.5], the default stretch's own strain cap
# (simulate.max_stretch_strain: a deeper crimp could not straighten within it), and damping log-uniform from the
# paper's 1.5 down to a thirtieth (0.05), so that a crimp can unfold before the stretch reaches sigma_max at 0.1 m/s.
# It was stated after studies/sim_stiffening's fits of all 16 knits had been read (crimp 0.10-1.52, damping
# 0.056-1.92), so it is not blind to the real textiles the sim-to-real comparison tests on: its rows say so.
#   make exp PROFILE=stiffening
simulate:
  crimp_max: 1.5
  damping_min: 0.05
  max_approach_m: 0.4         # a deep crimp's slack cloth touches the sphere later (studies/sim_stiffening_stable)
  max_stretch_strain: 3.0     # the stretch must unfold a crimp of 1.5 before its springs load
train_sim:
  variants: [baseline, oracle, ec1, ec2, ec5]
report:
  profile: stiffening
