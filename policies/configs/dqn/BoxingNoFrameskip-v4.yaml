# Boxing on pixels: the standard settings of default.yaml (zoo: 1e7 steps, buffer 1e5, C 1000).
obs_type: pixels
