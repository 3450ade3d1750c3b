"""The other filters' kernels: the Laplace filter (:mod:`.laplace`) and the bootstrap particle
filter (:mod:`.pf`)."""
