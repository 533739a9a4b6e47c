"""Holes -> order -> motions -> one validated trajectory."""
