"""Identification of the rig's parameters from excitation runs (thesis sections 3.4, 4.3.3-4.3.4, appendix B).

One module per step, each reading recordings and writing a file the next
step reads; ``rt-identify`` (``rt.identify_cli``) runs them. See docs/identification.md.
"""
