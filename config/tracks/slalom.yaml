name: slalom
description: "A flat sprint slalom (open): a 30 m run-up, five gates in turns of radius 12 m, 30 m to the line."
closed: false
segments:
  - {straight_m: 30}
  - {arc_radius_m: 12, angle_deg: 45}
  - {arc_radius_m: 12, angle_deg: -90}
  - {arc_radius_m: 12, angle_deg: 90}
  - {arc_radius_m: 12, angle_deg: -90}
  - {arc_radius_m: 12, angle_deg: 90}
  - {arc_radius_m: 12, angle_deg: -45}
  - {straight_m: 30}
