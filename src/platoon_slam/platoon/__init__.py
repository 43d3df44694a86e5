"""The platoon: the robots' procedure (Sec. 3.1) and, later, its estimator (Eqs. 1-4)."""
