# VideoPinball on the 128-byte RAM (the seed's VideoPinball-ramNoFrameskip-v4 no longer exists in ale-py 0.12):
# MLP 512-256-256 as the seed, same frame skip / no-op starts / episodic life as pixels.
obs_type: ram
hidden: [512, 256, 256]
head_hidden: 0
lr: 1.0e-4
save_replay: false
