# labelformer refine input=<first-stage dir with track rows> output=<dir>
#   [domain=urban|highway] [refiner.method=none|labelformer|auto4d|3dal] [refiner.checkpoint=<file.pt>]
# Only what differs from the defaults lives here (`labelformer refine --show-config` prints them all):
# the shipped LabelFormer of the domain, refiner batches of 16 tracks / 1,200 frames, 2 refine actors.
