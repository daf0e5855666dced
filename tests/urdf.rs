//! The URDF reader and input validation: `models/panda.urdf` gives the embedded sample model with
//! Franka's joint names, limits and link masses; unknown frames, unreadable files and URDFs the
//! model cannot hold are errors naming the culprit; algorithm inputs of the wrong length or with
//! non-finite values are refused.

use preimpact::algorithm::{
    compute_mass_and_gravity, coriolis_torque, crba, forward_kinematics,
    frame_classical_acceleration_bias, generalized_gravity, nonlinear_effects, rnea,
};
use preimpact::{sample_models, Data, Error, GazFriction, Model};
use std::path::{Path, PathBuf};

fn panda_urdf_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models/panda.urdf")
}

#[test]
fn file_model_equals_sample_model() {
    let from_file = Model::from_urdf(panda_urdf_path()).expect("models/panda.urdf is valid");
    let sample = sample_models::panda();
    assert_eq!(from_file, sample);
    assert_eq!(from_file.name, "panda");
}

#[test]
fn panda_dimensions_and_joint_names() {
    let model = sample_models::panda();
    assert_eq!(model.nq, 7);
    assert_eq!(model.nv, 7);
    assert_eq!(model.joints.len(), 7);
    assert_eq!(model.inertias.len(), 7);
    let names: Vec<&str> = model.joints.iter().map(|j| j.name.as_str()).collect();
    let expected: Vec<String> = (1..=7).map(|i| format!("panda_joint{i}")).collect();
    assert_eq!(names, expected);
    for (i, j) in model.joints.iter().enumerate() {
        assert_eq!(model.joint_id(&j.name), Some(i));
        // A serial chain: each joint hangs from the previous one.
        assert_eq!(j.parent, i.checked_sub(1), "{}", j.name);
    }
    assert_eq!(
        model.joint_id("panda_finger_joint1"),
        None,
        "fixed joints are frames"
    );
    assert_eq!(model.gravity, nalgebra::Vector3::new(0.0, 0.0, -9.81));
}

#[test]
fn panda_limits_match_franka_datasheet() {
    // q_min, q_max [rad], dq_max [rad/s], tau_max [N·m] from Franka's robot specification.
    let table = [
        [-2.8973, 2.8973, 2.175, 87.0],
        [-1.7628, 1.7628, 2.175, 87.0],
        [-2.8973, 2.8973, 2.175, 87.0],
        [-3.0718, -0.0698, 2.175, 87.0],
        [-2.8973, 2.8973, 2.61, 12.0],
        [-0.0175, 3.7525, 2.61, 12.0],
        [-2.8973, 2.8973, 2.61, 12.0],
    ];
    let model = sample_models::panda();
    for (j, [lo, hi, vel, eff]) in model.joints.iter().zip(table) {
        let l = j.limits;
        assert_eq!(
            [l.lower, l.upper, l.velocity, l.effort],
            [lo, hi, vel, eff],
            "{}",
            j.name
        );
    }
    let column = |k: usize| table.iter().map(|r| r[k]).collect::<Vec<f64>>();
    assert_eq!(model.lower_position_limit(), column(0));
    assert_eq!(model.upper_position_limit(), column(1));
    assert_eq!(model.velocity_limit(), column(2));
    assert_eq!(model.effort_limit(), column(3));
}

/// Every `<mass value="…"/>` of a URDF document.
fn urdf_masses(xml: &str) -> Vec<f64> {
    xml.split("<mass value=\"")
        .skip(1)
        .map(|rest| {
            let value = &rest[..rest.find('"').expect("closing quote")];
            value.parse().expect("a number")
        })
        .collect()
}

#[test]
fn total_mass_is_the_sum_of_link_masses() {
    let xml = std::fs::read_to_string(panda_urdf_path()).expect("readable URDF");
    let masses = urdf_masses(&xml);
    let links = xml.matches("<link name=").count();
    assert_eq!(masses.len(), links, "one inertial per link");
    let expected: f64 = masses.iter().sum();
    let model = sample_models::panda();
    let total = model.root_inertia.mass + model.inertias.iter().map(|i| i.mass).sum::<f64>();
    assert!(
        (total - expected).abs() <= 1e-12 * expected,
        "{total} vs {expected}"
    );
    // The base (link0) is fixed to the world and is the only mass there.
    assert!((model.root_inertia.mass - masses[0]).abs() <= 1e-15);
    assert!(model.inertias.iter().all(|i| i.mass > 0.0));
}

#[test]
fn frame_lookup() {
    let model = sample_models::panda();
    let tcp = model.frame_id(sample_models::PANDA_TCP).expect("TCP frame");
    assert_eq!(model.frames[tcp].name, sample_models::PANDA_TCP);
    for name in ["panda_link0", "panda_link7", "panda_hand", "panda_joint4"] {
        let f = model.frame_id(name).expect("known frame");
        assert_eq!(model.frames[f].name, name);
    }
    let r = model.frame_id("panda_link9");
    match r {
        Err(Error::UnknownFrame { ref name, known }) => {
            assert_eq!(name, "panda_link9");
            assert_eq!(known, model.frames.len());
        }
        ref other => panic!("expected UnknownFrame, got {other:?}"),
    }
    assert!(r.unwrap_err().to_string().contains("panda_link9"));
}

#[test]
fn unreadable_file_is_a_read_error_naming_the_path() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/no_such_robot.urdf");
    let err = Model::from_urdf(&path).expect_err("missing file");
    match &err {
        Error::UrdfRead { path: p, .. } => assert_eq!(p, &path),
        other => panic!("expected UrdfRead, got {other:?}"),
    }
    assert!(
        err.to_string().contains(&path.display().to_string()),
        "{err}"
    );
    // A directory cannot be read as a file either.
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    let err = Model::from_urdf(&dir).expect_err("a directory");
    assert!(matches!(err, Error::UrdfRead { .. }), "{err:?}");
    assert!(
        err.to_string().contains(&dir.display().to_string()),
        "{err}"
    );
}

#[test]
fn malformed_xml_is_a_read_error() {
    let err = Model::from_urdf_str("<robot name=\"x\"><link name=\"a\">").expect_err("truncated");
    assert!(matches!(err, Error::UrdfRead { .. }), "{err:?}");
    assert!(!err.to_string().contains('\n'), "one line: {err}");
}

/// A two-link robot: `base` → joint `shoulder` → `arm`, with knobs for what the tests break.
struct Mini {
    joint_type: &'static str,
    parent: &'static str,
    child: &'static str,
    axis: &'static str,
    lower: &'static str,
    upper: &'static str,
    arm_mass: &'static str,
    /// Leave the `arm` link out.
    no_arm: bool,
    /// Add a `stray` link no joint connects.
    extra_link: bool,
}

impl Default for Mini {
    fn default() -> Self {
        Mini {
            joint_type: "revolute",
            parent: "base",
            child: "arm",
            axis: "0 0 1",
            lower: "-1.0",
            upper: "1.0",
            arm_mass: "2.0",
            no_arm: false,
            extra_link: false,
        }
    }
}

fn link(name: &str, mass: &str) -> String {
    format!(
        r#"<link name="{name}"><inertial><origin xyz="0 0 0.1" rpy="0 0 0"/><mass value="{mass}"/>
        <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.03"/></inertial></link>"#
    )
}

impl Mini {
    fn xml(&self) -> String {
        let extra = if self.extra_link {
            link("stray", "1.0")
        } else {
            String::new()
        };
        format!(
            r#"<?xml version="1.0"?>
<robot name="mini">
  {base}
  {arm}
  {extra}
  <joint name="shoulder" type="{ty}">
    <origin xyz="0 0 0.3" rpy="0 0 0"/>
    <parent link="{parent}"/>
    <child link="{child}"/>
    <axis xyz="{axis}"/>
    <limit lower="{lower}" upper="{upper}" effort="10" velocity="1"/>
  </joint>
</robot>"#,
            base = link("base", "1.0"),
            arm = if self.no_arm {
                String::new()
            } else {
                link("arm", self.arm_mass)
            },
            ty = self.joint_type,
            parent = self.parent,
            child = self.child,
            axis = self.axis,
            lower = self.lower,
            upper = self.upper,
        )
    }

    fn error(&self) -> String {
        match Model::from_urdf_str(&self.xml()) {
            Ok(m) => panic!("expected an error, got a model with {} joints", m.nv),
            Err(e) => {
                let msg = e.to_string();
                assert!(!msg.contains('\n'), "one line: {msg}");
                msg
            }
        }
    }
}

#[test]
fn the_mini_robot_is_valid() {
    let model = Model::from_urdf_str(&Mini::default().xml()).expect("valid mini URDF");
    assert_eq!(model.nv, 1);
    assert_eq!(model.joints[0].name, "shoulder");
    assert_eq!(model.inertias[0].mass, 2.0);
    assert_eq!(model.root_inertia.mass, 1.0);
    let prismatic = Mini {
        joint_type: "prismatic",
        ..Mini::default()
    };
    assert_eq!(Model::from_urdf_str(&prismatic.xml()).expect("valid").nv, 1);
    let continuous = Mini {
        joint_type: "continuous",
        ..Mini::default()
    };
    let model = Model::from_urdf_str(&continuous.xml()).expect("valid");
    assert_eq!(model.joints[0].limits.lower, f64::NEG_INFINITY);
    assert_eq!(model.joints[0].limits.upper, f64::INFINITY);
}

#[test]
fn joint_axes_are_normalised() {
    let unit = Model::from_urdf_str(&Mini::default().xml()).expect("valid");
    let long = Model::from_urdf_str(
        &Mini {
            axis: "0 0 2.5",
            ..Mini::default()
        }
        .xml(),
    )
    .expect("valid");
    assert_eq!(long.joints[0].axis(), unit.joints[0].axis());
    let skew = Model::from_urdf_str(
        &Mini {
            axis: "1 1 0",
            ..Mini::default()
        }
        .xml(),
    )
    .expect("valid");
    let a = skew.joints[0].axis();
    assert!((a.norm() - 1.0).abs() <= 1e-15, "{a}");
    assert!((a.x - a.y).abs() <= 1e-15 && a.z == 0.0, "{a}");
}

#[test]
fn two_root_links_are_refused() {
    let msg = Mini {
        extra_link: true,
        ..Mini::default()
    }
    .error();
    assert!(msg.contains("root"), "{msg}");
    assert!(msg.contains("base") && msg.contains("stray"), "{msg}");
}

#[test]
fn planar_and_floating_joints_are_refused() {
    for ty in ["planar", "floating"] {
        let msg = Mini {
            joint_type: ty,
            ..Mini::default()
        }
        .error();
        assert!(msg.contains("shoulder"), "{ty}: {msg}");
        assert!(msg.to_lowercase().contains(ty), "{ty}: {msg}");
    }
}

#[test]
fn joint_naming_a_missing_child_link_is_refused() {
    let msg = Mini {
        child: "ghost",
        no_arm: true,
        ..Mini::default()
    }
    .error();
    assert!(msg.contains("ghost"), "{msg}");
}

/// A misspelled child name: the joint names a link that does not exist, and the link meant
/// is left unconnected. The message must point at the joint or the missing name.
#[test]
fn joint_naming_a_misspelled_child_link_is_refused_naming_it() {
    let msg = Mini {
        child: "ghost",
        ..Mini::default()
    }
    .error();
    assert!(msg.contains("ghost") || msg.contains("shoulder"), "{msg}");
}

#[test]
fn joint_naming_a_missing_parent_link_is_refused_naming_it() {
    let msg = Mini {
        parent: "ghost",
        ..Mini::default()
    }
    .error();
    assert!(msg.contains("ghost") || msg.contains("shoulder"), "{msg}");
}

#[test]
fn lower_limit_above_upper_is_refused() {
    let msg = Mini {
        lower: "1.5",
        upper: "-1.5",
        ..Mini::default()
    }
    .error();
    assert!(msg.contains("shoulder"), "{msg}");
    assert!(msg.contains("1.5"), "{msg}");
}

#[test]
fn zero_axis_is_refused() {
    for ty in ["revolute", "prismatic"] {
        let msg = Mini {
            joint_type: ty,
            axis: "0 0 0",
            ..Mini::default()
        }
        .error();
        assert!(
            msg.contains("shoulder") && msg.contains("axis"),
            "{ty}: {msg}"
        );
    }
}

#[test]
fn non_finite_or_negative_mass_is_refused() {
    for mass in ["-1.0", "NaN", "inf"] {
        let msg = Mini {
            arm_mass: mass,
            ..Mini::default()
        }
        .error();
        assert!(msg.contains("'arm'"), "mass {mass}: {msg}");
        assert!(msg.contains("mass"), "mass {mass}: {msg}");
    }
}

const Q: [f64; 7] = [0.1, -0.3, 0.2, -2.0, 0.1, 1.7, 0.4];

#[test]
fn joint_vectors_of_the_wrong_length_are_refused() {
    let model = sample_models::panda();
    let mut data = Data::new(&model);
    let z = [0.0; 7];
    for n in [0, 6, 8] {
        let bad = vec![0.0; n];
        let results = [
            forward_kinematics(&model, &mut data, &bad),
            crba(&model, &mut data, &bad),
            compute_mass_and_gravity(&model, &mut data, &bad),
            generalized_gravity(&model, &mut data, &bad),
            rnea(&model, &mut data, &bad, &z, &z),
            rnea(&model, &mut data, &Q, &bad, &z),
            rnea(&model, &mut data, &Q, &z, &bad),
            nonlinear_effects(&model, &mut data, &Q, &bad),
            coriolis_torque(&model, &mut data, &Q, &bad),
            frame_classical_acceleration_bias(&model, &mut data, &Q, &bad, 0).map(|_| ()),
            GazFriction::panda().torque_into(&bad, &mut [0.0; 7]),
            GazFriction::panda().torque_into(&z, &mut vec![0.0; n]),
        ];
        for (k, r) in results.into_iter().enumerate() {
            match r {
                Err(Error::SizeMismatch {
                    input, required, ..
                }) => assert_eq!((input, required), (n, 7), "call {k}"),
                other => panic!("call {k} with length {n}: expected SizeMismatch, got {other:?}"),
            }
        }
    }
}

#[test]
fn non_finite_joint_values_are_refused_with_their_index() {
    let model = sample_models::panda();
    let mut data = Data::new(&model);
    let z = [0.0; 7];
    for (index, value) in [(0, f64::NAN), (3, f64::INFINITY), (6, f64::NEG_INFINITY)] {
        let mut bad = Q;
        bad[index] = value;
        let results = [
            ("q", forward_kinematics(&model, &mut data, &bad)),
            ("q", crba(&model, &mut data, &bad)),
            ("q", compute_mass_and_gravity(&model, &mut data, &bad)),
            ("q", generalized_gravity(&model, &mut data, &bad)),
            ("q", rnea(&model, &mut data, &bad, &z, &z)),
            ("dq", rnea(&model, &mut data, &Q, &bad, &z)),
            ("ddq", rnea(&model, &mut data, &Q, &z, &bad)),
            ("dq", nonlinear_effects(&model, &mut data, &Q, &bad)),
            ("dq", coriolis_torque(&model, &mut data, &Q, &bad)),
            (
                "dq",
                frame_classical_acceleration_bias(&model, &mut data, &Q, &bad, 0).map(|_| ()),
            ),
        ];
        for (k, (what, r)) in results.into_iter().enumerate() {
            let err = r.expect_err("non-finite input");
            match err {
                Error::NotFinite {
                    what: w,
                    index: i,
                    value: v,
                } => {
                    assert_eq!((w, i), (what, index), "call {k}");
                    assert!(v.is_nan() == value.is_nan() && (v.is_nan() || v == value));
                }
                ref other => panic!("call {k}: expected NotFinite, got {other:?}"),
            }
            assert!(
                err.to_string().contains(&format!("{what}[{index}]")),
                "call {k}: {err}"
            );
        }
    }
    // Refused calls leave nothing behind: the workspace computes as a fresh one does.
    compute_mass_and_gravity(&model, &mut data, &Q).expect("valid q");
    let mut fresh = Data::new(&model);
    compute_mass_and_gravity(&model, &mut fresh, &Q).expect("valid q");
    assert_eq!(data.mass_matrix, fresh.mass_matrix);
    assert_eq!(data.gravity_torque, fresh.gravity_torque);
}
