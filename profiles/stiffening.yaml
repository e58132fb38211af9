# Textiles that stiffen (issue 60; studies/sim_stiffening_stable): the default's 20 textiles k = 20, 25, ..., 115,
# each a crimped cloth (sim/mesh.py) whose crimp comes from Halton points (sim/dataset.textile_specs), with the
# settings that made every crimped fit of the real knits finish its episode. Table I across n_EC runs on them
# (all five variants: studies/sim_stiffening_table1). Values not listed here are params.yaml's (the default profile).
#
# The sampling range is a stated prior read off the simulator's own settings, not off any real curve: crimp over
# [0, 1.5], the default stretch's strain cap (simulate.max_stretch_strain: a deeper crimp could not straighten
# within it), and the scene's (the paper's) spring damping 1.5 for every textile. A first prior that also sampled
# the damping log-uniformly down to 0.05 failed the stability guard on 5 of 20 textiles (node speed above 20 m/s;
# every one with damping <= 0.2 at k >= 55): studies/sim_stiffening_table1/README.md. The prior was stated after
# studies/sim_stiffening's fits of the 16 knits had been read (crimp 0.10-1.52).
#   make exp PROFILE=stiffening
simulate:
  crimp_max: 1.5
  max_approach_m: 0.4         # a deep crimp's slack cloth touches the sphere later (studies/sim_stiffening_stable)
  max_stretch_strain: 3.0     # the stretch must unfold a crimp of 1.5 before its springs load
train_sim:
  variants: [baseline, oracle, ec1, ec2, ec5]
report:
  profile: stiffening
