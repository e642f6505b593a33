// robotkit quadruped: parametric printed parts (OpenSCAD). Every dimension that the MuJoCo
// twin uses is a parameter here; sim_models/quadruped/robot.xml takes the same numbers.
// Render one part: openscad -D 'part="thigh"' -o thigh.stl quadruped.scad

part = "assembly";        // "torso_plate", "thigh", "shank", or "assembly" (preview only)

// -- the numbers the twin shares (metres in the MJCF, millimetres here) -------------------
thigh_length = 60;        // hip axis to knee axis          (robot.xml: thigh fromto 0.06)
shank_length = 70;        // knee axis to foot centre       (robot.xml: shank fromto 0.07)
foot_radius = 12;         // rubber foot                    (robot.xml: foot size 0.012)
hip_x = 75;               // hip axes at (±hip_x, ±hip_y)   (robot.xml: thigh pos)
hip_y = 75;
hip_servo_y = 60;         // hip servo body centres          (robot.xml: *_hip_servo pos)
torso = [200, 110, 50];   // envelope of frame + battery    (robot.xml: torso size ×2)

// -- MG996R-class servo (datasheet outline) --------------------------------------------
servo_body = [40.7, 19.7, 42.9];
servo_tab_span = 54;      // mounting tab length
servo_spline_offset = 10; // spline axis from the body's end

wall = 3;
link_width = 14;
horn_hole = 22;           // clearance for the round horn's hub

module servo_pocket() {
  // body cut-out plus the tab screw holes
  cube([servo_body[0] + 0.6, servo_body[1] + 0.6, 100], center = true);
  for (s = [-1, 1]) translate([s * servo_tab_span / 2 - s * 3, 0, 0])
    cylinder(d = 3.2, h = 100, center = true, $fn = 16);
}

module torso_plate() {
  // wider than the torso box where the hip servos sit, so their pockets have a wall outside
  plate_width = 2 * (hip_servo_y + servo_body[1] / 2 + wall);
  difference() {
    translate([0, 0, wall / 2]) cube([torso[0], plate_width, wall], center = true);
    for (sx = [-1, 1], sy = [-1, 1])
      translate([sx * hip_x, sy * hip_servo_y, 0]) servo_pocket();
    // battery strap slots
    for (sx = [-1, 1]) translate([sx * 25, 0, 0]) cube([4, 30, 100], center = true);
  }
}

module link(length, end_radius) {
  // a flat link between two axes: a round horn end and a far end
  hull() {
    cylinder(r = link_width / 2 + 2, h = wall, $fn = 48);
    translate([length, 0, 0]) cylinder(r = end_radius, h = wall, $fn = 48);
  }
}

module thigh() {
  // the hip servo's horn bolts to the near end; the knee servo sits in the far end
  difference() {
    union() {
      link(thigh_length, servo_body[1] / 2 + wall);
      translate([thigh_length - servo_spline_offset, 0, 0])
        translate([-(servo_body[0] / 2 + wall), -(servo_body[1] / 2 + wall), 0])
          cube([servo_body[0] + 2 * wall, servo_body[1] + 2 * wall, wall]);
    }
    cylinder(d = horn_hole / 2, h = 100, center = true, $fn = 32);
    translate([thigh_length - servo_spline_offset + servo_body[0] / 2 - servo_spline_offset, 0, 0])
      servo_pocket();
  }
}

module shank() {
  difference() {
    union() {
      link(shank_length, link_width / 2);
      translate([shank_length, 0, 0]) cylinder(r = foot_radius - 2, h = wall, $fn = 48);
    }
    cylinder(d = horn_hole / 2, h = 100, center = true, $fn = 32);
    translate([shank_length, 0, 0]) cylinder(d = 3.2, h = 100, center = true, $fn = 16);
  }
}

if (part == "torso_plate") torso_plate();
else if (part == "thigh") thigh();
else if (part == "shank") shank();
else {
  torso_plate();
  for (sx = [-1, 1], sy = [-1, 1])
    translate([sx * hip_x, sy * hip_y, -10]) rotate([90, 0, 0]) {
      rotate([0, 0, -90 + 28.6]) thigh();   // standing pose: hip 0.5 rad
    }
}
