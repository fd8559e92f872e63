<!--
  Shadow Dexterous Hand (right hand, five fingers, fixed wrist), written for ftm_jax.
  No meshes: simple capsule / box / sphere geoms, all with collisions disabled.

  WORLD FRAME = the FtM paper's hand frame (shared/reference/NOTES.md):
    right hand, palm facing -Z, fingers pointing along +X, thumb on the +Y side, little finger on the
    -Y side; at q = 0 the index finger lies in the X-Z plane (y = 0) at 30 deg to +X, pointing down
    toward -Z, i.e. along (cos30, 0, -sin30); the index knuckle (FFJ4/FFJ3 axis crossing) is the origin.

  PALM FRAME P (body `palm`) = the frame of MuJoCo Menagerie's `rh_palm` body: fingers extend along
  +z_p, the index/thumb side is +x_p, flexion curls the fingers toward -y_p (palm faces -y_p).
  Its axes in the world:
    x_p = (0, 1, 0)
    y_p = (sin30, 0, cos30)
    z_p = (cos30, 0, -sin30)
  and its origin is at -(0.033 x_p + 0.095 z_p) = (-0.095 cos30, -0.033, 0.095 sin30), so that the index
  knuckle, at (0.033, 0, 0.095) in P, sits at the world origin. Every number below the palm is given in
  the local frames of the corresponding Menagerie bodies, unchanged, so the finger kinematics and
  inertias are identical to the Menagerie model's (with its wrist joints at 0).

  SOURCES (figures only; the structure and text of this file are this project's own):
    [SPEC] Shadow Robot Company, "Shadow Dexterous Hand - Technical Specification", 2013:
           phalanx lengths, fingers: proximal 45 mm, middle 25 mm, distal 26 mm;
           thumb: proximal 38 mm, middle 32 mm, distal 27.5 mm.
    [MJM]  MuJoCo Menagerie shadow_hand/right_hand.xml (Shadow Hand E3M5, Apache-2.0):
           knuckle and thumb-base positions/orientations in rh_palm, joint axes, joint ranges,
           per-body inertials (pos, quat, mass, diaginertia), joint armature.
  The phalanx lengths of [SPEC] agree with the body offsets of [MJM] (45 / 25 mm, 38 / 32 mm); the
  distal lengths (26 / 27.5 mm) are not in [MJM] and place the fingertip sites.
  Joint ranges are [MJM]'s radian values (degrees in comments).

  Joints are all independent: no tendons (the real hand couples J1/J2 of FF/MF/RF/LF), no equality
  constraints, no actuators. Damping/frictionloss of [MJM] are left out (not used by the quasi-static
  assessment); armature (reflected motor inertia, [MJM] 0.0002) is kept so that the joint-space mass
  matrix equals [MJM]'s.
-->
<mujoco model="ftm_shadow_hand">
  <compiler angle="radian" autolimits="true"/>
  <option gravity="0 0 -9.81"/>

  <default>
    <default class="hand">
      <!-- [MJM] armature 0.0002 on every hand joint -->
      <joint type="hinge" limited="true" armature="0.0002"/>
      <geom contype="0" conaffinity="0" group="1" rgba="0.2 0.2 0.22 1"/>
      <site group="2" size="0.002" rgba="1 0.2 0.2 1"/>
      <default class="link">
        <geom rgba="0.75 0.75 0.78 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <!-- Fixed palm (no wrist joints). Frame P as stated at the top. -->
    <body name="palm" childclass="hand" pos="-0.08227241335952168 -0.033 0.0475"
          xyaxes="0 1 0  0.5 0 0.8660254037844387">
      <!-- [MJM] rh_palm inertial -->
      <inertial mass="0.3" pos="0 0 0.035" quat="1 0 0 1" diaginertia="0.0005287 0.0003581 0.000191"/>
      <geom name="palm_plate" type="box" pos="0.005 0 0.045" size="0.04 0.011 0.045"/>

      <!-- ===================== first finger (index) ===================== -->
      <!-- [MJM] knuckle at (0.033, 0, 0.095) in P -->
      <body name="ffknuckle" pos="0.033 0 0.095">
        <inertial mass="0.008" pos="0 0 0" quat="0.5 0.5 -0.5 0.5" diaginertia="3.2e-07 2.6e-07 2.6e-07"/>
        <!-- abduction, [MJM] axis -y, -20..20 deg -->
        <joint name="FFJ4" axis="0 -1 0" range="-0.349066 0.349066"/>
        <geom type="sphere" size="0.009"/>
        <body name="ffproximal">
          <inertial mass="0.03" pos="0 0 0.0225" quat="1 0 0 1" diaginertia="1e-05 9.8e-06 1.8e-06"/>
          <!-- MCP flexion, [MJM] axis +x, -15..90 deg -->
          <joint name="FFJ3" axis="1 0 0" range="-0.261799 1.5708"/>
          <geom class="link" type="capsule" fromto="0 0 0  0 0 0.045" size="0.0095"/>
          <!-- [SPEC]/[MJM] proximal phalanx 45 mm -->
          <body name="ffmiddle" pos="0 0 0.045">
            <inertial mass="0.017" pos="0 0 0.0125" quat="1 0 0 1" diaginertia="2.7e-06 2.6e-06 8.7e-07"/>
            <!-- PIP flexion, [MJM] axis +x, 0..90 deg -->
            <joint name="FFJ2" axis="1 0 0" range="0 1.5708"/>
            <geom class="link" type="capsule" fromto="0 0 0  0 0 0.025" size="0.009"/>
            <!-- [SPEC]/[MJM] middle phalanx 25 mm -->
            <body name="ffdistal" pos="0 0 0.025">
              <inertial mass="0.013" pos="0 0 0.0130769" quat="1 0 0 1" diaginertia="1.28092e-06 1.12092e-06 5.3e-07"/>
              <!-- DIP flexion, [MJM] axis +x, 0..90 deg -->
              <joint name="FFJ1" axis="1 0 0" range="0 1.5708"/>
              <!-- capsule surface ends at the tip (0.018 + 0.008 = 0.026) -->
              <geom class="link" type="capsule" fromto="0 0 0  0 0 0.018" size="0.008"/>
              <!-- [SPEC] distal phalanx 26 mm -->
              <site name="ff_tip" pos="0 0 0.026"/>
            </body>
          </body>
        </body>
      </body>

      <!-- ===================== middle finger ===================== -->
      <!-- [MJM] knuckle at (0.011, 0, 0.099) in P -->
      <body name="mfknuckle" pos="0.011 0 0.099">
        <inertial mass="0.008" pos="0 0 0" quat="0.5 0.5 -0.5 0.5" diaginertia="3.2e-07 2.6e-07 2.6e-07"/>
        <joint name="MFJ4" axis="0 -1 0" range="-0.349066 0.349066"/>
        <geom type="sphere" size="0.009"/>
        <body name="mfproximal">
          <inertial mass="0.03" pos="0 0 0.0225" quat="1 0 0 1" diaginertia="1e-05 9.8e-06 1.8e-06"/>
          <joint name="MFJ3" axis="1 0 0" range="-0.261799 1.5708"/>
          <geom class="link" type="capsule" fromto="0 0 0  0 0 0.045" size="0.0095"/>
          <body name="mfmiddle" pos="0 0 0.045">
            <inertial mass="0.017" pos="0 0 0.0125" quat="1 0 0 1" diaginertia="2.7e-06 2.6e-06 8.7e-07"/>
            <joint name="MFJ2" axis="1 0 0" range="0 1.5708"/>
            <geom class="link" type="capsule" fromto="0 0 0  0 0 0.025" size="0.009"/>
            <body name="mfdistal" pos="0 0 0.025">
              <inertial mass="0.013" pos="0 0 0.0130769" quat="1 0 0 1" diaginertia="1.28092e-06 1.12092e-06 5.3e-07"/>
              <joint name="MFJ1" axis="1 0 0" range="0 1.5708"/>
              <geom class="link" type="capsule" fromto="0 0 0  0 0 0.018" size="0.008"/>
              <site name="mf_tip" pos="0 0 0.026"/>
            </body>
          </body>
        </body>
      </body>

      <!-- ===================== ring finger ===================== -->
      <!-- [MJM] knuckle at (-0.011, 0, 0.095) in P; abduction axis +y (mirrored w.r.t. FF/MF) -->
      <body name="rfknuckle" pos="-0.011 0 0.095">
        <inertial mass="0.008" pos="0 0 0" quat="0.5 0.5 -0.5 0.5" diaginertia="3.2e-07 2.6e-07 2.6e-07"/>
        <joint name="RFJ4" axis="0 1 0" range="-0.349066 0.349066"/>
        <geom type="sphere" size="0.009"/>
        <body name="rfproximal">
          <inertial mass="0.03" pos="0 0 0.0225" quat="1 0 0 1" diaginertia="1e-05 9.8e-06 1.8e-06"/>
          <joint name="RFJ3" axis="1 0 0" range="-0.261799 1.5708"/>
          <geom class="link" type="capsule" fromto="0 0 0  0 0 0.045" size="0.0095"/>
          <body name="rfmiddle" pos="0 0 0.045">
            <inertial mass="0.017" pos="0 0 0.0125" quat="1 0 0 1" diaginertia="2.7e-06 2.6e-06 8.7e-07"/>
            <joint name="RFJ2" axis="1 0 0" range="0 1.5708"/>
            <geom class="link" type="capsule" fromto="0 0 0  0 0 0.025" size="0.009"/>
            <body name="rfdistal" pos="0 0 0.025">
              <inertial mass="0.013" pos="0 0 0.0130769" quat="1 0 0 1" diaginertia="1.28092e-06 1.12092e-06 5.3e-07"/>
              <joint name="RFJ1" axis="1 0 0" range="0 1.5708"/>
              <geom class="link" type="capsule" fromto="0 0 0  0 0 0.018" size="0.008"/>
              <site name="rf_tip" pos="0 0 0.026"/>
            </body>
          </body>
        </body>
      </body>

      <!-- ===================== little finger ===================== -->
      <!-- [MJM] metacarpal joint at (-0.033, 0, 0.02071) in P, knuckle 0.06579 further along its z -->
      <body name="lfmetacarpal" pos="-0.033 0 0.02071">
        <inertial mass="0.03" pos="0 0 0.04" quat="1 0 0 1" diaginertia="1.638e-05 1.45e-05 4.272e-06"/>
        <!-- palm cupping, [MJM] axis (sin35, 0, cos35), 0..45 deg -->
        <joint name="LFJ5" axis="0.573576 0 0.819152" range="0 0.785398"/>
        <geom type="box" pos="0 0 0.033" size="0.01 0.011 0.028"/>
        <body name="lfknuckle" pos="0 0 0.06579">
          <inertial mass="0.008" pos="0 0 0" quat="0.5 0.5 -0.5 0.5" diaginertia="3.2e-07 2.6e-07 2.6e-07"/>
          <joint name="LFJ4" axis="0 1 0" range="-0.349066 0.349066"/>
          <geom type="sphere" size="0.009"/>
          <body name="lfproximal">
            <inertial mass="0.03" pos="0 0 0.0225" quat="1 0 0 1" diaginertia="1e-05 9.8e-06 1.8e-06"/>
            <joint name="LFJ3" axis="1 0 0" range="-0.261799 1.5708"/>
            <geom class="link" type="capsule" fromto="0 0 0  0 0 0.045" size="0.0095"/>
            <body name="lfmiddle" pos="0 0 0.045">
              <inertial mass="0.017" pos="0 0 0.0125" quat="1 0 0 1" diaginertia="2.7e-06 2.6e-06 8.7e-07"/>
              <joint name="LFJ2" axis="1 0 0" range="0 1.5708"/>
              <geom class="link" type="capsule" fromto="0 0 0  0 0 0.025" size="0.009"/>
              <body name="lfdistal" pos="0 0 0.025">
                <inertial mass="0.013" pos="0 0 0.0130769" quat="1 0 0 1" diaginertia="1.28092e-06 1.12092e-06 5.3e-07"/>
                <joint name="LFJ1" axis="1 0 0" range="0 1.5708"/>
                <geom class="link" type="capsule" fromto="0 0 0  0 0 0.018" size="0.008"/>
                <site name="lf_tip" pos="0 0 0.026"/>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- ===================== thumb ===================== -->
      <!-- [MJM] thumb base at (0.034, -0.00858, 0.029) in P, tilted 45 deg about y_p
           (quaternion as given there, normalised by MuJoCo) -->
      <body name="thbase" pos="0.034 -0.00858 0.029" quat="0.92388 0 0.382683 0">
        <inertial mass="0.01" pos="0 0 0" diaginertia="1.6e-07 1.6e-07 1.6e-07"/>
        <!-- base rotation, [MJM] axis -z, -60..60 deg -->
        <joint name="THJ5" axis="0 0 -1" range="-1.0472 1.0472"/>
        <geom type="sphere" size="0.012"/>
        <body name="thproximal">
          <inertial mass="0.04" pos="0 0 0.019" diaginertia="1.36e-05 1.36e-05 3.13e-06"/>
          <!-- [MJM] axis +x, 0..70 deg -->
          <joint name="THJ4" axis="1 0 0" range="0 1.22173"/>
          <geom class="link" type="capsule" fromto="0 0 0  0 0 0.038" size="0.0105"/>
          <!-- [SPEC]/[MJM] thumb proximal phalanx 38 mm -->
          <body name="thhub" pos="0 0 0.038">
            <inertial mass="0.005" pos="0 0 0" diaginertia="1e-06 1e-06 3e-07"/>
            <!-- [MJM] axis +x, -12..12 deg -->
            <joint name="THJ3" axis="1 0 0" range="-0.20944 0.20944"/>
            <geom type="sphere" size="0.011"/>
            <body name="thmiddle">
              <inertial mass="0.02" pos="0 0 0.016" diaginertia="5.1e-06 5.1e-06 1.21e-06"/>
              <!-- [MJM] axis -y, -40..40 deg -->
              <joint name="THJ2" axis="0 -1 0" range="-0.698132 0.698132"/>
              <geom class="link" type="capsule" fromto="0 0 0  0 0 0.032" size="0.0095"/>
              <!-- [SPEC]/[MJM] thumb middle phalanx 32 mm; [MJM] distal frame turned -90 deg about z -->
              <body name="thdistal" pos="0 0 0.032" quat="1 0 0 -1">
                <inertial mass="0.017" pos="0 0 0.0145588" quat="1 0 0 1" diaginertia="2.37794e-06 2.27794e-06 1e-06"/>
                <!-- [MJM] axis +x, -15..90 deg -->
                <joint name="THJ1" axis="1 0 0" range="-0.261799 1.5708"/>
                <geom class="link" type="capsule" fromto="0 0 0  0 0 0.0185" size="0.009"/>
                <!-- [SPEC] thumb distal phalanx 27.5 mm -->
                <site name="th_tip" pos="0 0 0.0275"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
