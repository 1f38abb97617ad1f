name: eco loop
description: >-
  An eco-marathon-like loop (1551 m): a rectangle of 400 m and 250 m straights joined by four
  90 deg turns of radius 40 m; one 250 m straight climbs 8 m (3.2 %), the other comes back down.
closed: true
segments:
  - {straight_m: 400}
  - {arc_radius_m: 40, angle_deg: 90}
  - {straight_m: 250, rise_m: 8}
  - {arc_radius_m: 40, angle_deg: 90}
  - {straight_m: 400}
  - {arc_radius_m: 40, angle_deg: 90}
  - {straight_m: 250, rise_m: -8}
  - {arc_radius_m: 40, angle_deg: 90}
