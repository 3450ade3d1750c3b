"""The pieces of a chain: proposals and the motion prior (:mod:`.moves`), the spatial index
(:mod:`.grid`) and the mode search (:mod:`.mode`)."""
