# Collision geometry of the LR Mate 200iD/7L with its tool: capsules along the links (Fig. 4.2).
# Each capsule is the segment a-b in the named link's frame swept by a sphere of the radius
# (a == b makes a sphere). Metres. CHOSEN to enclose the robot's published outline with a few
# millimetres to spare; the chapter-4 collision filter and the CFS planner use these capsules.
capsules:
  - {name: turret,    link: link_1, a: [0.000, 0.0, -0.200], b: [0.000, 0.0, 0.000], radius: 0.090}
  - {name: upper_arm, link: link_2, a: [0.000, 0.0,  0.000], b: [0.000, 0.0, 0.440], radius: 0.075}
  - {name: elbow,     link: link_3, a: [0.000, 0.0,  0.000], b: [0.080, 0.0, 0.035], radius: 0.070}
  - {name: forearm,   link: link_4, a: [0.080, 0.0,  0.000], b: [0.360, 0.0, 0.000], radius: 0.055}
  - {name: wrist,     link: link_5, a: [0.000, 0.0,  0.000], b: [0.000, 0.0, 0.000], radius: 0.060}
  - {name: tool,      link: link_6, a: [0.020, 0.0,  0.000], b: [0.150, 0.0, 0.000], radius: 0.045}
