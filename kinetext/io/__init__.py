"""Files in and out: BVH, KIT-ML MMM XML, HumanML3D folders (the Motion they return: kinetext.motion.types)."""
