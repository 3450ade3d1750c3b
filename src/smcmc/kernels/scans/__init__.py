"""One scan of each sampler: the paper's Algorithms 1 and 3 as published (:mod:`.paper`), and for
any number of targets on the superposition kernels the standard sampler (:mod:`.standard`),
exact delayed acceptance with the screen (:mod:`.delayed`) and the fast sampler (:mod:`.fast`)."""
