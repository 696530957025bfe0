"""The calibration model names, apart from the models themselves, so that a command line can
offer them without loading the fitting code (and scipy) first."""

MODEL_NAMES = ("common", "paper", "similarity", "affine", "homography", "physical", "auto")
