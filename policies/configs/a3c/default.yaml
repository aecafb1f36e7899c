# A3C (Mnih et al. 2016) on Atari: n-step 5, shared RMSProp, entropy 0.01, the A3C paper's conv net. The settings
# are the defaults of A3CConfig in policies/a3c.py (and AtariOptions in policies/atari.py), each with its type and
# one line of doc (`detctl config a3c --env ENV` lists them); keys set here, in an <env>.yaml or a profile
# override them.
{}
