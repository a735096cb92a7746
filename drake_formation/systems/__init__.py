"""Thin Drake LeafSystems over the NumPy law in :mod:`drake_formation.model.law`."""
