"""Quadrupeds in Blender (seed ch. 8): marker armatures of solved clips, and their retargeting."""
