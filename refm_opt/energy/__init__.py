"""The motion energy: CasADi terms (built once per rig, clip length and mask) and their NumPy twins."""
