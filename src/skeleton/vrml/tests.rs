use super::super::transform::test_support::{
    Expected, assert_joints, every_prefix, geometry_fault, lines_with, mutations,
};
use glam::DVec3;

use super::lexer::{Num, NumKind, Tok};
use super::*;

const DIAMOND_MAN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/hanim/DiamondManLOA-0.wrl");

fn read(path: &str) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn at(line: u32, column: u32) -> SourcePos {
    SourcePos { line, column }
}

/// The error's variant name, position and message.
/// A fault in segment geometry: the skeleton loads, without meshes, the fault kept.
fn fault(text: &str) -> (&'static str, SourcePos, String) {
    geometry_fault(parse_vrml(text))
}

fn error(text: &str) -> (&'static str, SourcePos, String) {
    match parse_vrml(text) {
        Ok(m) => panic!("expected an error, got {} joints", m.joints.len()),
        Err(ModelError::Syntax { pos, message }) => ("Syntax", pos, message),
        Err(ModelError::Invalid { pos, message }) => ("Invalid", pos, message),
        Err(ModelError::NoHumanoid { pos, message }) => ("NoHumanoid", pos, message),
        Err(e @ ModelError::File(_)) => panic!("unexpected {e}"),
    }
}

/// PROTO-less H-Anim nodes around a skeleton `body` that starts on line 3.
fn doc(body: &str) -> String {
    format!("#VRML V2.0 utf8\nHAnimHumanoid {{ name \"h\" skeleton [\n{body}\n] }}\n")
}

/// Computed independently of this crate by `tests/data/models/independent_centres.py` (a
/// regex tokenizer with brace matching + 4×4 matrices from Rodrigues' formula). No joint has
/// a translation or a non-identity rotation (r_ankle's `rotation 0 0 1 0` is the identity),
/// and the rotated `*_adjust` Transforms in the segments hold no joints, so these are the
/// files' `center` values; the order and parents check the whole tree.
const DIAMOND_MAN_JOINTS: &[Expected] = &[
    ("HumanoidRoot", None, [0.0, 0.824, 0.0277]),
    ("sacroiliac", Some("HumanoidRoot"), [0.0, 0.9149, 0.0016]),
    ("l_hip", Some("sacroiliac"), [0.0961, 0.9124, -0.0001]),
    ("l_knee", Some("l_hip"), [0.104, 0.4867, 0.0308]),
    ("l_ankle", Some("l_knee"), [0.1101, 0.0656, -0.0736]),
    ("r_hip", Some("sacroiliac"), [-0.095, 0.9171, 0.0029]),
    ("r_knee", Some("r_hip"), [-0.0867, 0.4913, 0.0318]),
    ("r_ankle", Some("r_knee"), [-0.0801, 0.0712, -0.0766]),
    ("vl1", Some("HumanoidRoot"), [-0.00405, 1.07, -0.0275]),
    ("l_shoulder", Some("vl1"), [0.2029, 1.4376, -0.0387]),
    ("l_elbow", Some("l_shoulder"), [0.2014, 1.1357, -0.0682]),
    ("l_wrist", Some("l_elbow"), [0.1984, 0.8663, -0.0583]),
    ("r_shoulder", Some("vl1"), [-0.1907, 1.4407, -0.0325]),
    ("r_elbow", Some("r_shoulder"), [-0.1949, 1.1388, -0.062]),
    ("r_wrist", Some("r_elbow"), [-0.1959, 0.8694, -0.0521]),
    ("vc4", Some("vl1"), [0.0, 1.43, -0.0458]),
    ("skullbase", Some("vc4"), [0.0044, 1.6209, 0.0236]),
];

#[test]
fn diamond_man_loads() {
    let model = parse_vrml(&read(DIAMOND_MAN)).unwrap();
    assert_eq!(model.name, "humanoid");
    assert_eq!(model.format, ModelFormat::Vrml97);
    assert_eq!(model.joints.len(), 17);
    assert_joints(&model, DIAMOND_MAN_JOINTS);
    let parent = |name: &str| {
        let j = model.joints.iter().find(|j| j.name == name).unwrap();
        model.joints[j.parent.unwrap()].name.as_str()
    };
    assert_eq!(parent("l_shoulder"), "vl1");
    assert_eq!(parent("skullbase"), "vc4");
    assert_eq!(parent("vl1"), "HumanoidRoot");
    // Positions are the DEF keywords; tabs count as one column.
    assert_eq!(model.joints[0].pos, at(203, 5));
    assert_eq!(model.joints[9].pos, at(296, 6));
    assert_eq!(model.joints[16].pos, at(438, 3));
}

#[test]
fn tokens() {
    let text = "a.b -1.5e3 0x1F \"q\\\"\\\\\\n\" , # c\n[ { } ] +.5 7";
    let toks: Vec<_> = tokenize(text).unwrap().into_iter().map(|t| (t.tok, t.pos)).collect();
    let num = |value, kind| Tok::Num(Num { value, kind });
    assert_eq!(
        toks,
        [
            (Tok::Ident("a"), at(1, 1)),
            (Tok::Period, at(1, 2)),
            (Tok::Ident("b"), at(1, 3)),
            (num(-1500.0, NumKind::Float), at(1, 5)),
            (num(31.0, NumKind::Hex), at(1, 12)),
            (Tok::Str("q\"\\\\n".into()), at(1, 17)),
            (Tok::LBracket, at(2, 1)),
            (Tok::LBrace, at(2, 3)),
            (Tok::RBrace, at(2, 5)),
            (Tok::RBracket, at(2, 7)),
            (num(0.5, NumKind::Float), at(2, 9)),
            (num(7.0, NumKind::Int), at(2, 13)),
            (Tok::Eof, at(2, 14)),
        ]
    );
}

#[test]
fn proto_defaults_transforms_and_h_anim_1_1_fields() {
    // H-Anim 1.1 style: a `Humanoid` PROTO with `humanoidBody`, a `Joint` PROTO whose default
    // translation is (0 0 1). Humanoid: rotation ½ turn about Y, so (x y z) ↦ (−x y −z).
    // root: default translation (0 0 1) + centre (0 1 0) → (0 1 −1) in the world.
    // Between root and child a Transform (1 0 0) rotated a quarter about +Z, then a
    // `Segment`. child: translation 0 0 0 given, centre (1 0 0) → Transform: (1 0 0) +
    // Rz(90°)(1 0 0) = (1 1 0) → root (translation (0 0 1), no rotation): (1 1 1) →
    // humanoid: (−1 1 −1).
    let text = "#VRML V2.0 utf8\n\
        PROTO Humanoid [ exposedField SFString name \"\" exposedField SFRotation rotation 0 0 1 0\n\
          exposedField MFNode humanoidBody [] ] { Group { children IS humanoidBody } }\n\
        PROTO Joint [ exposedField SFString name \"\" exposedField SFVec3f translation 0 0 1\n\
          exposedField SFVec3f center 0 0 0 exposedField MFNode children [] ] { Group { } }\n\
        EXTERNPROTO Segment [ exposedField MFNode children field SFString name ] \"seg.wrl#Segment\"\n\
        DEF H Humanoid { name \"old\" rotation 0 1 0 3.141592653589793 humanoidBody [\n\
          DEF hanim_root Joint { center 0 1 0 children [\n\
            Transform { translation 1 0 0 rotation 0 0 1 1.5707963267948966 children [\n\
              Segment { children [ Joint { name \"child\" translation 0 0 0 center 1 0 0 } ] }\n\
            ] }\n\
          ] }\n\
        ] }\n\
        ROUTE H.name TO H.name\n";
    let model = parse_vrml(text).unwrap();
    assert_eq!(model.name, "old");
    assert_joints(&model, &[("root", None, [0.0, 1.0, -1.0]), ("child", Some("root"), [-1.0, 1.0, -1.0])]);
}

#[test]
fn scale_with_centre_on_a_site_and_a_parent_joint() {
    // Parent: centre (1 0 0), scale 2 about it. A Site below it (translation (0 1 0)) holds
    // the child at centre (2 0 0): site (2 1 0) → parent: (1 0 0) + 2·(1 1 0) = (3 2 0).
    let text = doc("HAnimJoint { name \"p\" center 1 0 0 scale 2 2 2 children [\n\
         HAnimSite { translation 0 1 0 children HAnimJoint { name \"c\" center 2 0 0 } } ] }");
    let model = parse_vrml(&text).unwrap();
    assert_joints(&model, &[("p", None, [1.0, 0.0, 0.0]), ("c", Some("p"), [3.0, 2.0, 0.0])]);
}

#[test]
fn script_interfaces_and_comments_are_skipped() {
    let text = doc("DEF S Script { eventIn SFTime t field SFFloat k 1 url \"x.js\" } # note\n\
         HAnimJoint { name \"r\" }, Group { children [ USE S ] }");
    let model = parse_vrml(&text).unwrap();
    assert_eq!(model.joints.len(), 1);
}

#[test]
fn byte_order_mark_is_skipped() {
    let model =
        parse_vrml("\u{feff}#VRML V2.0 utf8\nHAnimHumanoid { skeleton HAnimJoint { name \"r\" } }").unwrap();
    assert_eq!(model.joints[0].pos, at(2, 26));
}

#[test]
fn unbalanced_braces() {
    assert_eq!(
        error("#VRML V2.0 utf8\nGroup { children [\n  Transform { }\n]\n"),
        ("Syntax", at(5, 1), "expected '}' to close Group opened at 2:7, found the end of the file".into())
    );
    assert_eq!(
        error("#VRML V2.0 utf8\nGroup { }\n  }\n"),
        ("Syntax", at(3, 3), "expected a node, found '}'".into())
    );
    assert_eq!(
        error("Group { children [ Group { } }"),
        ("Syntax", at(1, 30), "expected a list item or ']', found '}'".into())
    );
}

#[test]
fn unterminated_string() {
    assert_eq!(
        error("#VRML V2.0 utf8\nWorldInfo {\n  title \"DiamondMan }\n"),
        ("Syntax", at(3, 9), "unterminated string".into())
    );
}

#[test]
fn unknown_proto_less_node_with_a_bad_field() {
    // Unknown node types are read generically, but a field still needs a value…
    assert_eq!(
        error("Widget {\n  size 1 2 3\n  color\n}"),
        ("Syntax", at(4, 1), "expected a field value, found '}'".into())
    );
    // …its values must be well-formed numbers…
    assert_eq!(error("Widget { size 1 2 3x }"), ("Syntax", at(1, 19), "'3x' is not a number".into()));
    // …and a number is not a field name.
    assert_eq!(
        error("Widget { 5 }"),
        ("Syntax", at(1, 10), "expected a field name or '}' in Widget, found a number".into())
    );
}

#[test]
fn non_number_in_center() {
    // `abc` ends the number run, so `center` has one number; the PROTO-less joint reports it
    // when its centre is read.
    assert_eq!(
        error(&doc("HAnimJoint { name \"r\"\n  center 0 abc 0 }")),
        ("Invalid", at(4, 3), "center of HAnimJoint: expected 3 numbers, found 1 number".into())
    );
    assert_eq!(
        error(&doc("HAnimJoint { name \"r\" center 0 0x10 0 }")),
        ("Invalid", at(3, 23), "center of HAnimJoint: hex integer 16 where a float is expected".into())
    );
}

#[test]
fn two_element_center_against_a_proto_interface() {
    // With a PROTO the type is known while parsing.
    let text = "PROTO HAnimJoint [ exposedField SFVec3f center 0 0 0 ] { Group {} }\n\
                HAnimHumanoid { skeleton HAnimJoint {\n   center 0 1 } }";
    assert_eq!(
        error(text),
        ("Invalid", at(3, 4), "center of HAnimJoint: expected 3 numbers, found 2 numbers".into())
    );
    let text = "PROTO HAnimJoint [ exposedField SFVec3f center 0 0 0 ] { Group {} }\n\
                HAnimJoint { centre 0 1 0 }";
    assert_eq!(error(text), ("Invalid", at(2, 14), "PROTO HAnimJoint declares no field 'centre'".into()));
}

#[test]
fn use_of_undefined_def() {
    assert_eq!(
        error(&doc("DEF hanim_r HAnimJoint { name \"r\" }\n] joints [ USE hanim_r\n  USE hanim_x")),
        ("Invalid", at(5, 3), "USE 'hanim_x' refers to no DEF before it".into())
    );
    // A PROTO body has its own DEF names.
    let (kind, pos, _) = error("DEF a Group {}\nPROTO P [] { Group { children USE a } }");
    assert_eq!((kind, pos), ("Invalid", at(2, 31)));
}

#[test]
fn duplicate_joint_name_and_double_placement() {
    assert_eq!(
        error(&doc(
            "HAnimJoint { name \"r\" children [\n  HAnimJoint { name \"a\" }\n  HAnimJoint { name \"a\" } ] }"
        )),
        ("Invalid", at(5, 3), "two joints are named 'a', the other at 4:3".into())
    );
    assert_eq!(
        error(&doc(
            "HAnimJoint { name \"r\" children [\n  DEF A HAnimJoint { name \"a\" }\n  Group { children USE A } ] }"
        )),
        ("Invalid", at(5, 20), "joint 'a' (DEF at 4:3) is placed twice in the skeleton, first at 4:3".into())
    );
}

#[test]
fn odd_values() {
    let (kind, pos, message) = error(&doc("HAnimJoint { name \"r\" children [ 1 \"s\" ] }"));
    assert_eq!((kind, pos), ("Syntax", at(3, 36)), "{message}");
    assert_eq!(error("Group { children IS kids }"), ("Invalid", at(1, 18), "IS outside a PROTO body".into()));
    assert_eq!(error("#VRML V1.0 ascii\n").0, "Syntax");
    assert_eq!(
        error("PROTO P [ field SFWhat x 1 ] { Group {} }"),
        ("Syntax", at(1, 17), "unknown field type 'SFWhat'".into())
    );
    let (kind, pos, _) = error(&doc("HAnimJoint { name \"r\" rotation 0 0 0 2 }"));
    assert_eq!((kind, pos), ("Invalid", at(3, 23)));
    assert_eq!(
        error(&doc("DEF hanim_r HAnimJoint { name 5 }")),
        ("Invalid", at(3, 26), "name of HAnimJoint: expected a string, found 1 number".into())
    );
}

#[test]
fn no_humanoid_or_no_joints() {
    let (kind, pos, _) = error("#VRML V2.0 utf8\nGroup { }\n");
    assert_eq!((kind, pos), ("NoHumanoid", at(1, 1)));
    let (kind, pos, _) = error("#VRML V2.0 utf8\nTransform { children HAnimHumanoid { } }\n");
    assert_eq!((kind, pos), ("NoHumanoid", at(2, 22)));
}

#[test]
fn deep_nesting_is_reported_not_overflowed() {
    let text = format!("{}{}", "Group { children [ ".repeat(300), "] } ".repeat(300));
    let (kind, pos, message) = error(&text);
    assert_eq!((kind, message.as_str()), ("Invalid", "nesting deeper than 256 nodes"));
    assert_eq!(pos, at(1, 1 + 256 * 19));
    // A chain of USEs is deep without deep text; the skeleton walk bounds it too.
    let mut text = String::from("DEF g0 Group { children HAnimJoint { name \"j\" } }\n");
    for i in 1..300 {
        text.push_str(&format!("DEF g{i} Group {{ children USE g{} }}\n", i - 1));
    }
    text.push_str("HAnimHumanoid { skeleton USE g299 }");
    let (kind, _, message) = error(&text);
    assert_eq!((kind, message.as_str()), ("Invalid", "nesting deeper than 256 nodes"));
}

#[test]
fn exponential_use_fan_out_stays_cheap() {
    let mut body = String::from("DEF g0 Group { }\n");
    for i in 1..=60 {
        body.push_str(&format!("DEF g{i} Group {{ children [ USE g{0} USE g{0} ] }}\n", i - 1));
    }
    let text = doc(&format!("HAnimJoint {{ name \"r\" children [ {body} ] }}"));
    assert_eq!(parse_vrml(&text).unwrap().joints.len(), 1);
}

#[test]
fn no_panic_on_any_prefix() {
    every_prefix(&read(DIAMOND_MAN), parse_vrml);
}

#[test]
fn no_panic_on_random_mutations() {
    let text = read(DIAMOND_MAN);
    let hot = lines_with(&text, "HAnim");
    let loaded = mutations(&text, &hot, 0x2545_F491_4F6C_DD1D, 3000, parse_vrml);
    eprintln!("{loaded} of 3000 mutants loaded");
    assert!(loaded > 300, "only {loaded} of 3000 mutants loaded");
}

#[test]
fn diamond_man_has_one_diamond_on_the_pelvis() {
    let text = read(DIAMOND_MAN);
    let model = parse_vrml(&text).unwrap();
    // 17 segments, one with a Shape: the pelvis's diamond (DEF keyword at 211:6, after tabs).
    assert_eq!(model.segments.len(), 1);
    let s = &model.segments[0];
    assert_eq!((s.name.as_str(), s.joint_name.as_str(), s.pos), ("pelvis", "sacroiliac", at(211, 6)));
    assert_eq!(model.joints[s.joint].name, "sacroiliac");
    // The sacroiliac has only a centre, so the diamond stays where its points are: around
    // the humanoid's origin, 1 cm each way.
    let points = [
        [0.0, 0.01, 0.0],
        [-0.01, 0.0, 0.0],
        [0.0, 0.0, 0.01],
        [0.01, 0.0, 0.0],
        [0.0, 0.0, -0.01],
        [0.0, -0.01, 0.0],
    ];
    assert_eq!(s.vertices, points.map(DVec3::from));
    // Eight triangles: the `-1`s of its coordIndex, counted in the text.
    let index = &text[text.find("coordIndex [").unwrap()..];
    let index = &index[..index.find(']').unwrap()];
    assert_eq!(index.matches("-1").count(), 8);
    assert_eq!(s.triangles.len(), 8);
    assert_eq!(s.triangles[..2], [[0, 1, 2], [0, 2, 3]]);
}

#[test]
fn segment_geometry_through_nested_transforms_and_use() {
    // The X3D loader's test of the same name, in VRML: humanoid scale 2, root turned a
    // quarter about +Y about (0 1 0); the same expected points, worked out there.
    let text = "#VRML V2.0 utf8\n\
        HAnimHumanoid { name \"h\" scale 2 2 2 skeleton [\n\
        HAnimJoint { name \"r\" center 0 1 0 rotation 0 1 0 1.5707963267948966 children [\n\
          HAnimSegment { name \"s\" children [\n\
            Transform { translation 1 0 0 rotation 0 0 1 1.5707963267948966 children Group { children [\n\
              DEF quad Shape { appearance Appearance { } geometry IndexedFaceSet { coordIndex [ 0 1 2 3 -1 0 2 4 ]\n\
                coord DEF pts Coordinate { point [ 0 0 0, 1 0 0, 1 1 0, 0 1 0, 0 0 1 ] } } }\n\
            ] } }\n\
            Transform { translation 0 0 5 children USE quad }\n\
            Shape { geometry IndexedTriangleSet { index [ 0 1 2 ] ccw FALSE coord USE pts } }\n\
            Transform { rotation 0 0 0 1 }\n\
            Shape { geometry Box { } }\n\
          ] }\n\
          HAnimJoint { name \"c\" center 0 2 0 children DEF hanim_c_seg HAnimSegment { children\n\
            Shape { geometry TriangleSet { coord Coordinate { point [ 0 0 0 1 0 0 0 1 0 ] } } } } }\n\
        ] }\n\
        ] }\n";
    let model = parse_vrml(text).unwrap();
    assert_eq!(model.segments.len(), 2);
    let s = &model.segments[0];
    assert_eq!((s.name.as_str(), s.joint, s.joint_name.as_str(), s.pos), ("s", 0, "r", at(4, 1)));
    assert_eq!(s.vertices.len(), 15);
    let near = |a: DVec3, b: [f64; 3]| (a - DVec3::from(b)).length() < 1e-12;
    assert!(near(s.vertices[0], [0.0, 0.0, -2.0]), "{}", s.vertices[0]);
    assert!(near(s.vertices[1], [0.0, 2.0, -2.0]), "{}", s.vertices[1]);
    assert!(near(s.vertices[5], [10.0, 0.0, 0.0]), "{}", s.vertices[5]);
    assert!(near(s.vertices[10], [0.0, 0.0, 0.0]), "{}", s.vertices[10]);
    assert_eq!(s.triangles, [[0, 1, 2], [0, 2, 3], [0, 2, 4], [5, 6, 7], [5, 7, 8], [5, 7, 9], [10, 12, 11]]);
    let c = &model.segments[1];
    assert_eq!(
        (c.name.as_str(), c.joint_name.as_str(), c.triangles.as_slice()),
        ("c_seg", "c", &[[0, 1, 2]][..])
    );
    assert!(near(c.vertices[1], [0.0, 0.0, -2.0]), "{}", c.vertices[1]);
}

#[test]
fn malformed_segment_geometry_is_reported_where_it_is() {
    let shape = |geometry: &str| {
        doc(&format!(
            "HAnimJoint {{ name \"r\" children HAnimSegment {{ name \"s\" children Shape {{\n{geometry} }} }} }}"
        ))
    };
    // An index past the three points: at the `7` (line 4), naming the segment.
    assert_eq!(
        fault(&shape(
            "geometry IndexedFaceSet { coord Coordinate { point [ 0 0 0 1 0 0 0 1 0 ] }\n  coordIndex [ 0 1 2 -1,\n 0 7 1 ] }"
        )),
        (
            "Invalid",
            at(6, 4),
            "segment 's', IndexedFaceSet: coordIndex[5] = 7 is out of range: there are 3 points".into()
        )
    );
    assert_eq!(
        fault(&shape(
            "geometry IndexedFaceSet { coord Coordinate { point [ 0 0 0 1 0 0 0 1 0 ] } coordIndex [ 0 1 2.5 ] }"
        )),
        ("Invalid", at(4, 93), "coordIndex of IndexedFaceSet: 2.5 is not a 32-bit integer".into())
    );
    assert_eq!(
        fault(&shape(
            "geometry IndexedFaceSet { coord Coordinate { point [ 0 0 0 1 0 0 0 1 ] } coordIndex [ 0 1 2 ] }"
        )),
        ("Invalid", at(4, 46), "point of Coordinate: 8 numbers, not a multiple of 3".into())
    );
    let (kind, pos, message) = fault(&shape(
        "geometry IndexedTriangleSet { coord Coordinate { point [ 0 0 0 1 0 0 0 1 0 ] } index [ 0 1 2 1 ] }",
    ));
    assert_eq!((kind, pos), ("Invalid", at(4, 80)), "{message}");
    assert!(message.contains("index has 4 values, not a multiple of 3"), "{message}");
    assert_eq!(
        fault(&shape("geometry TriangleSet { coord Coordinate { point [ 0 0 0 1 0 0 0 1 0 ] } ccw 1 }")),
        ("Invalid", at(4, 73), "ccw of TriangleSet: expected TRUE or FALSE, found 1 number".into())
    );
}

#[test]
fn exponential_use_fan_out_of_shapes_is_bounded() {
    let mut body = String::from(
        "DEF g0 Group { children Shape { geometry TriangleSet { coord Coordinate { point [ 0 0 0 1 0 0 0 1 0 ] } } } }\n",
    );
    for i in 1..=40 {
        body.push_str(&format!("DEF g{i} Group {{ children [ USE g{0} USE g{0} ] }}\n", i - 1));
    }
    let text = doc(&format!("HAnimJoint {{ name \"r\" children HAnimSegment {{ children [ {body} ] }} }}"));
    let (kind, _, message) = fault(&text);
    assert_eq!(kind, "Invalid");
    assert!(message.starts_with("segment geometry exceeds"), "{message}");
}
