# labelformer simulate output=<folder or URL> [preset=urban|highway] [num_snippets=N] [seed=S]
#   [replay_from=<AV2 logs>: re-sense their real trajectories instead]
# Only what differs from the defaults lives here (`labelformer simulate --show-config` prints them all):
# 4 urban snippets of 15 s at seed 0, 2 simulator actors on a local Ray of 2 CPUs.
