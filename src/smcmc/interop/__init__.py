"""Bridges between smcmc and other tracking libraries; each is an optional extra.

:mod:`smcmc.interop.stonesoup`
    Stone Soup (``pip install 'smcmc[stonesoup]'``): conversions of scans, truth, priors, times
    and models both ways, a detection simulator of the Poisson point model, and a Stone Soup
    ``Tracker`` running smcmc's streaming tracker.

Importing this package imports no optional library; importing a bridge without its library
installed raises an ``ImportError`` that names the extra to install.
"""
