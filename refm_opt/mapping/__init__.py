"""Mapping of any rig's joints onto the canonical 65-joint topology."""
