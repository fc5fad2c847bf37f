# labelformer first-stage input=<dir> output=<dir> [domain=highway] [detector.checkpoint=<file.pt>]
#   [track_rows=true: also write <output>/<log_id>/track_rows.feather, the refiner's input]
# The defaults (`labelformer first-stage --show-config`) are the shipped settings: the shipped
# detector_<domain>.pt, the paper's tracker (supp. B) with its offline passes, a local Ray of 2 CPUs with 2 actors.
