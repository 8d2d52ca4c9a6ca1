//! The team as Foxglove's well-known messages: frame transforms and poses of the robots, and
//! a scene with the robots, the measured links, the tree coloured by h and the task places.

use foxglove::messages::{
    Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms, LinePrimitive,
    Point3, Pose, PosesInFrame, Quaternion, SceneEntity, SceneUpdate, TextPrimitive, Timestamp,
    Vector3, line_primitive,
};

use crate::topics::TreeEdge;

/// The fixed frame of every pose.
pub const WORLD_FRAME: &str = "world";
/// The Khepera IV's radius (m), for the robots' cylinders.
pub const ROBOT_RADIUS: f64 = 0.07;

/// One robot's pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotPose {
    /// Robot id.
    pub id: u16,
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading (rad).
    pub theta: f64,
}

/// A Foxglove timestamp from ns (saturating at the format's range).
pub fn timestamp(t_ns: u64) -> Timestamp {
    let sec = u32::try_from(t_ns / 1_000_000_000).unwrap_or(u32::MAX);
    Timestamp::new(sec, (t_ns % 1_000_000_000) as u32)
}

fn yaw(theta: f64) -> Quaternion {
    let h = 0.5 * if theta.is_finite() { theta } else { 0.0 };
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: h.sin(),
        w: h.cos(),
    }
}

fn pose(r: &RobotPose, z: f64) -> Pose {
    Pose {
        position: Some(Vector3 { x: r.x, y: r.y, z }),
        orientation: Some(yaw(r.theta)),
    }
}

/// `world` -> `robot_<id>` for every robot.
pub fn frame_transforms(t_ns: u64, robots: &[RobotPose]) -> FrameTransforms {
    FrameTransforms {
        transforms: robots
            .iter()
            .map(|r| FrameTransform {
                timestamp: Some(timestamp(t_ns)),
                parent_frame_id: WORLD_FRAME.into(),
                child_frame_id: format!("robot_{}", r.id),
                translation: Some(Vector3 {
                    x: r.x,
                    y: r.y,
                    z: 0.0,
                }),
                rotation: Some(yaw(r.theta)),
            })
            .collect(),
    }
}

/// Every robot's pose in `world`, in the order given.
pub fn poses(t_ns: u64, robots: &[RobotPose]) -> PosesInFrame {
    PosesInFrame {
        timestamp: Some(timestamp(t_ns)),
        frame_id: WORLD_FRAME.into(),
        poses: robots.iter().map(|r| pose(r, 0.0)).collect(),
    }
}

/// The colour of a link with barrier value `h` (dB): red when not certified (h < 0), from
/// yellow at h = 0 to green at h >= 5 dB, grey when unknown.
pub fn h_color(h: Option<f64>) -> Color {
    match h {
        Some(h) if h.is_finite() && h < 0.0 => Color {
            r: 0.9,
            g: 0.1,
            b: 0.1,
            a: 1.0,
        },
        Some(h) if h.is_finite() => {
            let s = (h / 5.0).clamp(0.0, 1.0);
            Color {
                r: 0.9 * (1.0 - s),
                g: 0.8,
                b: 0.1,
                a: 1.0,
            }
        }
        _ => Color {
            r: 0.6,
            g: 0.6,
            b: 0.6,
            a: 1.0,
        },
    }
}

fn min_h(e: &TreeEdge) -> Option<f64> {
    match (e.h_ab, e.h_ba) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

fn point(r: &RobotPose, z: f64) -> Point3 {
    Point3 { x: r.x, y: r.y, z }
}

/// The scene: entity `robots` (cylinders and id labels), `links` (the measured graph, thin
/// grey), `tree` (the tree's links coloured by the smaller h of the two directions, see
/// [`h_color`]) and `goals` (a cube per task place).
pub fn scene(
    t_ns: u64,
    robots: &[RobotPose],
    tree: &[TreeEdge],
    measured: &[(u16, u16)],
    goals: &[(u16, [f64; 2])],
) -> SceneUpdate {
    let ts = Some(timestamp(t_ns));
    let find = |id: u16| robots.iter().find(|r| r.id == id);
    let entity = |id: &str| SceneEntity {
        timestamp: ts,
        frame_id: WORLD_FRAME.into(),
        id: id.into(),
        ..SceneEntity::default()
    };
    let mut bots = entity("robots");
    for r in robots {
        bots.cylinders.push(CylinderPrimitive {
            pose: Some(pose(r, 0.025)),
            size: Some(Vector3 {
                x: 2.0 * ROBOT_RADIUS,
                y: 2.0 * ROBOT_RADIUS,
                z: 0.05,
            }),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: Some(Color {
                r: 0.2,
                g: 0.4,
                b: 0.9,
                a: 1.0,
            }),
        });
        bots.texts.push(TextPrimitive {
            pose: Some(pose(r, 0.12)),
            billboard: true,
            font_size: 14.0,
            scale_invariant: true,
            color: Some(Color {
                r: 1.0,
                g: 1.0,
                b: 1.0,
                a: 1.0,
            }),
            text: r.id.to_string(),
        });
    }
    let mut links = entity("links");
    let mut measured_line = LinePrimitive {
        r#type: line_primitive::Type::LineList as i32,
        thickness: 0.01,
        color: Some(Color {
            r: 0.7,
            g: 0.7,
            b: 0.7,
            a: 0.5,
        }),
        ..LinePrimitive::default()
    };
    for &(a, b) in measured {
        if let (Some(ra), Some(rb)) = (find(a), find(b)) {
            measured_line.points.push(point(ra, 0.01));
            measured_line.points.push(point(rb, 0.01));
        }
    }
    if !measured_line.points.is_empty() {
        links.lines.push(measured_line);
    }
    let mut tree_entity = entity("tree");
    let mut tree_line = LinePrimitive {
        r#type: line_primitive::Type::LineList as i32,
        thickness: 0.03,
        ..LinePrimitive::default()
    };
    for e in tree {
        if let (Some(ra), Some(rb)) = (find(e.a), find(e.b)) {
            let c = h_color(min_h(e));
            tree_line.points.push(point(ra, 0.03));
            tree_line.points.push(point(rb, 0.03));
            tree_line.colors.push(c);
            tree_line.colors.push(c);
        }
    }
    if !tree_line.points.is_empty() {
        tree_entity.lines.push(tree_line);
    }
    let mut goal_entity = entity("goals");
    for &(_, g) in goals {
        goal_entity.cubes.push(CubePrimitive {
            pose: Some(Pose {
                position: Some(Vector3 {
                    x: g[0],
                    y: g[1],
                    z: 0.02,
                }),
                orientation: Some(yaw(0.0)),
            }),
            size: Some(Vector3 {
                x: 0.06,
                y: 0.06,
                z: 0.04,
            }),
            color: Some(Color {
                r: 0.9,
                g: 0.6,
                b: 0.1,
                a: 0.8,
            }),
        });
    }
    SceneUpdate {
        deletions: vec![],
        entities: vec![bots, links, tree_entity, goal_entity],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_quaternion_rotates_about_z() {
        let q = yaw(std::f64::consts::FRAC_PI_2);
        // cos(pi/4), sin(pi/4).
        assert!((q.w - 0.5f64.sqrt()).abs() < 1e-12 && (q.z - 0.5f64.sqrt()).abs() < 1e-12);
        assert_eq!(timestamp(3_000_000_007), Timestamp::new(3, 7));
    }

    #[test]
    fn tree_is_coloured_by_its_weaker_direction() {
        let robots = [
            RobotPose {
                id: 0,
                x: 0.0,
                y: 0.0,
                theta: 0.0,
            },
            RobotPose {
                id: 4,
                x: 1.0,
                y: 0.0,
                theta: 0.0,
            },
        ];
        let tree = [TreeEdge {
            a: 0,
            b: 4,
            h_ab: Some(3.0),
            h_ba: Some(-0.5),
        }];
        let s = scene(0, &robots, &tree, &[(0, 4), (0, 9)], &[(0, [1.0, 1.0])]);
        let t = s.entities.iter().find(|e| e.id == "tree").unwrap();
        assert_eq!(t.lines[0].points.len(), 2);
        assert_eq!(t.lines[0].colors[0], h_color(Some(-0.5)));
        assert!(h_color(Some(-0.5)).r > h_color(Some(-0.5)).g);
        // The link to an unknown robot (9) is skipped.
        let l = s.entities.iter().find(|e| e.id == "links").unwrap();
        assert_eq!(l.lines[0].points.len(), 2);
        assert_eq!(
            s.entities
                .iter()
                .find(|e| e.id == "robots")
                .unwrap()
                .cylinders
                .len(),
            2
        );
    }
}
