"""The measurement models at kernel level: the interface every sampler calls (:mod:`.measurement`),
uniform clutter (:mod:`.uniform`), clutter maps (:mod:`.clutter_map`), the superposition record
of ``K`` targets (:mod:`.targets`) and per-point arrays for inspection (:mod:`.terms`)."""
