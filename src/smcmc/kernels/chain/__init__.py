"""The pieces of a chain: proposals and the motion prior (:mod:`.moves`), the guided joint draw
(:mod:`.guided`), the spatial index (:mod:`.grid`) and the mode search (:mod:`.mode`)."""
