name: hilly circuit
description: A 150 m straight climbing 6 m, a half circle of radius 30 m, the straight back down, a half circle (489 m).
closed: true
segments:
  - {straight_m: 150, rise_m: 6}
  - {arc_radius_m: 30, angle_deg: 180}
  - {straight_m: 150, rise_m: -6}
  - {arc_radius_m: 30, angle_deg: 180}
