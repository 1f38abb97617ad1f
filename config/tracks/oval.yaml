name: oval
description: Two 100 m straights joined by two half circles of radius 25 m (357 m, flat).
closed: true
segments:
  - {straight_m: 100}
  - {arc_radius_m: 25, angle_deg: 180}
  - {straight_m: 100}
  - {arc_radius_m: 25, angle_deg: 180}
