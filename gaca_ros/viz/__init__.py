"""Figures (matplotlib): the paper's plots from records, online trajectories and timelines."""
