"""Pure numpy core of ScanReel: containers, geometry and camera maths. Never imports bpy."""
