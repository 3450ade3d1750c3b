"""Subsampled Metropolis-Hastings decisions: the Bernstein stopping loop and the paper's ``decide``
(:mod:`.subsample`), and the Taylor proxies and their bounds (:mod:`.proxy`)."""
