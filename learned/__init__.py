"""Learned accelerator (torch): semantic encoder and refinement field.

Imports ``refm_opt``, never the reverse. The models arrive with their issues;
this package holds nothing yet beyond this note.
"""
