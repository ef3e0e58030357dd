//! The puppet as a URDF (`flinch export urdf`), for RViz, Foxglove's URDF layer and MoveIt.
//!
//! - The root link `hanim` is the humanoid frame of `flinch check --json` (+Y up, metres). A
//!   fixed joint `base_link_to_hanim` sets it under `base_link`, ROS's frame (+Z up, +X forward:
//!   the humanoid's front), so tools that assume Z up show the puppet standing.
//! - A link per LOA-1 segment, named as `segments[].name` of `check --json`, with its origin at
//!   its joint's centre and its axes aligned with the humanoid frame at rest. Its capsule is a
//!   cylinder and two spheres, as visual and as collision geometry.
//! - A revolute joint per servo axis, `<joint>_<k>_id<ID>` (`k`: the servo's place among its
//!   joint's, proximal-first), with the servo's limits, velocity limit and the model's stall
//!   torque; its value is the servo's joint angle in radians. A joint with several servos chains
//!   them through massless links `<joint>_<k>`; a passive joint is a fixed joint `<joint>`.
//!
//! The XML is written here: a dozen element kinds whose only text is names and numbers, so a
//! writer crate would add a dependency to escape five characters. Numbers are written at full
//! `f64` precision (Rust's shortest round-trip form).

use std::fmt::Write as _;

use glam::{DMat3, DQuat, DVec3, EulerRot};

use crate::proximity::BodyVolumes;
use crate::puppet::Puppet;
use crate::skeleton::{Joint, Segment};

/// The name of the link that is the humanoid frame.
pub const HANIM_LINK: &str = "hanim";
/// The name of the Z-up link above it.
pub const BASE_LINK: &str = "base_link";

/// The URDF of a puppet.
#[must_use]
pub fn urdf(puppet: &Puppet) -> String {
    let volumes = BodyVolumes::from_puppet(puppet);
    let mut x = String::new();
    let w = &mut x;
    line(w, 0, r#"<?xml version="1.0"?>"#);
    line(w, 0, &format!(r#"<robot name="{}">"#, escape(&puppet.name)));
    line(w, 1, &format!(r#"<link name="{BASE_LINK}"/>"#));
    line(w, 1, &format!(r#"<link name="{HANIM_LINK}"/>"#));
    // Columns: the humanoid's +X (left), +Y (up), +Z (front) in ROS's X-forward, Z-up frame.
    let hanim_in_base = DQuat::from_mat3(&DMat3::from_cols(DVec3::Y, DVec3::Z, DVec3::X));
    fixed_joint(w, "base_link_to_hanim", BASE_LINK, HANIM_LINK, DVec3::ZERO, hanim_in_base);

    for &joint in puppet.body.order() {
        let segment = joint.segment();
        let (parent_link, parent_center) = match puppet.body.parent(joint) {
            Some(p) => (p.segment().name(), puppet.body.rest_center(p)),
            None => (HANIM_LINK, DVec3::ZERO),
        };
        let origin = puppet.body.rest_center(joint) - parent_center;
        let servos = puppet.joint_servos[joint.index()].as_slice();
        if servos.is_empty() {
            fixed_joint(w, joint.name(), parent_link, segment.name(), origin, DQuat::IDENTITY);
        } else {
            let mut parent = parent_link.to_owned();
            for (k, &i) in servos.iter().enumerate() {
                let s = &puppet.servos[i];
                let last = k + 1 == servos.len();
                let child = if last { segment.name().to_owned() } else { intermediate_link(joint, k) };
                if !last {
                    line(w, 1, &format!(r#"<link name="{child}"/>"#));
                }
                let name = servo_joint_name(&format!("{}_{k}", joint.name()), s.id);
                line(w, 1, &format!(r#"<joint name="{name}" type="revolute">"#));
                line(w, 2, &format!(r#"<parent link="{parent}"/>"#));
                line(w, 2, &format!(r#"<child link="{child}"/>"#));
                let at = if k == 0 { origin } else { DVec3::ZERO };
                line(w, 2, &format!(r#"<origin xyz="{}" rpy="0 0 0"/>"#, vec3(at)));
                line(w, 2, &format!(r#"<axis xyz="{}"/>"#, vec3(s.axis)));
                line(
                    w,
                    2,
                    &format!(
                        r#"<limit lower="{}" upper="{}" effort="{}" velocity="{}"/>"#,
                        s.min_rad,
                        s.max_rad,
                        s.model.stall_torque_nm(),
                        s.velocity_limit_rad_s
                    ),
                );
                line(w, 1, "</joint>");
                parent = child;
            }
        }
        segment_link(w, segment, &volumes);
    }
    line(w, 0, "</robot>");
    x
}

/// The massless link after servo `k` of a joint with several.
#[must_use]
pub fn intermediate_link(joint: Joint, k: usize) -> String {
    format!("{}_{k}", joint.name())
}

fn segment_link(w: &mut String, segment: Segment, volumes: &BodyVolumes) {
    let c = volumes.local_capsule(segment);
    line(w, 1, &format!(r#"<link name="{}">"#, segment.name()));
    for element in ["visual", "collision"] {
        let axis = c.b - c.a;
        if axis.length() > 0.0 {
            let along = DQuat::from_rotation_arc(DVec3::Z, axis.normalize());
            let geometry = format!(r#"<cylinder radius="{}" length="{}"/>"#, c.radius_m, axis.length());
            shape(w, element, (c.a + c.b) * 0.5, along, &geometry);
        }
        for end in [c.a, c.b] {
            shape(w, element, end, DQuat::IDENTITY, &format!(r#"<sphere radius="{}"/>"#, c.radius_m));
        }
    }
    line(w, 1, "</link>");
}

fn shape(w: &mut String, element: &str, at: DVec3, rotation: DQuat, geometry: &str) {
    line(w, 2, &format!("<{element}>"));
    line(w, 3, &format!(r#"<origin xyz="{}" rpy="{}"/>"#, vec3(at), rpy(rotation)));
    line(w, 3, &format!("<geometry>{geometry}</geometry>"));
    line(w, 2, &format!("</{element}>"));
}

fn fixed_joint(w: &mut String, name: &str, parent: &str, child: &str, at: DVec3, rotation: DQuat) {
    line(w, 1, &format!(r#"<joint name="{name}" type="fixed">"#));
    line(w, 2, &format!(r#"<parent link="{parent}"/>"#));
    line(w, 2, &format!(r#"<child link="{child}"/>"#));
    line(w, 2, &format!(r#"<origin xyz="{}" rpy="{}"/>"#, vec3(at), rpy(rotation)));
    line(w, 1, "</joint>");
}

fn line(w: &mut String, indent: usize, text: &str) {
    let _ = writeln!(w, "{:indent$}{text}", "", indent = 2 * indent);
}

fn vec3(v: DVec3) -> String {
    // + 0.0 writes a negative zero as 0.
    format!("{} {} {}", v.x + 0.0, v.y + 0.0, v.z + 0.0)
}

/// URDF's roll, pitch, yaw: rotations about the fixed X, Y, Z axes, `R = Rz(yaw)·Ry(pitch)·Rx(roll)`.
fn rpy(q: DQuat) -> String {
    let (yaw, pitch, roll) = q.to_euler(EulerRot::ZYX);
    format!("{} {} {}", roll + 0.0, pitch + 0.0, yaw + 0.0)
}

fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

/// The URDF's revolute joint of a servo: its axis name (`<joint>_<k>`, as the logs name it)
/// and its ID, `<joint>_<k>_id<ID>`; the network's `JointState` names the servos so too.
#[must_use]
pub fn servo_joint_name(axis_name: &str, id: u8) -> String {
    format!("{axis_name}_id{id}")
}
