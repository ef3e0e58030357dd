//! Bad input never panics: seeded random byte mutations and truncations of every text flinch
//! parses from users — puppet and scenario TOML, OBJ meshes, control-socket lines (parsed and
//! turned into requests) — must each give `Ok` or an error, never a panic. (The model and BVH
//! parsers have their own prefix and mutation tests next to them.)

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

use crate::support::{Rng, root};
use flinch::config::PuppetFile;
use flinch::config::scenario::Scenario;
use flinch::proximity::obj::parse_obj;
use flinch::runtime::command::{Command, RequestContext};

/// Bytes a mutation writes: syntax of TOML, JSON and OBJ, digits and signs.
const ALPHABET: &[u8] = b"0123456789 .,-+eE\"'[]{}=#:/\\\ntrufalsninfvf";

/// `count` mutants of `text` (1–4 byte edits each: replace, insert or delete) and every 7th
/// prefix; `parse` must not panic on any. Returns how many mutants parsed.
fn mutate(name: &str, text: &str, seed: u64, count: usize, parse: impl Fn(&str) -> bool) -> usize {
    let mut rng = Rng::new(seed);
    let mut accepted = 0;
    let mut check = |candidate: &str, what: &str| match catch_unwind(AssertUnwindSafe(|| parse(candidate))) {
        Ok(ok) => accepted += usize::from(ok),
        Err(_) => panic!("{name}: panicked on {what}:\n{candidate}"),
    };
    for case in 0..count {
        let mut bytes = text.as_bytes().to_vec();
        for _ in 0..1 + (rng.range(0.0, 1.0) * 4.0) as usize {
            let at = ((rng.range(0.0, 1.0) * bytes.len() as f64) as usize).min(bytes.len().saturating_sub(1));
            let b = ALPHABET[(rng.range(0.0, 1.0) * ALPHABET.len() as f64) as usize % ALPHABET.len()];
            match (rng.range(0.0, 1.0) * 3.0) as u32 {
                0 if !bytes.is_empty() => bytes[at] = b,
                1 => bytes.insert(at, b),
                _ if !bytes.is_empty() => {
                    bytes.remove(at);
                }
                _ => bytes.push(b),
            }
        }
        // Only valid UTF-8 reaches the parsers (files are read as strings, lines too).
        if let Ok(s) = String::from_utf8(bytes) {
            check(&s, &format!("mutant {case}"));
        }
    }
    for end in (0..text.len()).step_by(7).filter(|&e| text.is_char_boundary(e)) {
        check(&text[..end], &format!("the first {end} bytes"));
    }
    accepted
}

fn read(rel: &str) -> (PathBuf, String) {
    let path = root().join(rel);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    (path, text)
}

#[test]
fn puppet_files_never_panic() {
    for (i, rel) in ["config/loa1-puppet.toml", "config/robotis-op3.toml"].iter().enumerate() {
        let (path, text) = read(rel);
        let dir = path.parent().unwrap().to_path_buf();
        let ok = mutate(rel, &text, 11 + i as u64, 600, |t| PuppetFile::parse(t, &path, &dir, None).is_ok());
        assert!(ok > 0, "{rel}: some mutants are harmless (comments, spaces)");
    }
}

#[test]
fn scenario_files_never_panic() {
    let dir = root().join("config/scenarios");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.ends_with(".toml"))
        .collect();
    names.sort();
    assert!(names.len() >= 10, "{names:?}");
    for (i, name) in names.iter().enumerate() {
        let (path, text) = read(&format!("config/scenarios/{name}"));
        // Mocap scenarios load their clip on every parse: fewer of them.
        let count = if text.contains("kind = \"bvh\"") { 25 } else { 150 };
        mutate(name, &text, 100 + i as u64, count, |t| Scenario::parse(t, &path, &dir, None).is_ok());
    }
}

#[test]
fn obj_meshes_never_panic() {
    let (path, text) = read("tests/data/hazards/tetrahedron.obj");
    // A richer file too: normals, texture coordinates, negative indices, polygons, groups.
    let rich = "# a quad and a triangle\no thing\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\n\
                vt 0 0\nvn 0 0 1\ng side\ns off\nf 1/1/1 2/1/1 3/1/1 4/1/1\nf -1 -2 -4\nusemtl x\n";
    for (i, t) in [text.as_str(), rich].iter().enumerate() {
        let ok = mutate("obj", t, 7 + i as u64, 3000, |t| parse_obj(t, Path::new(&path)).is_ok());
        assert!(ok > 0);
    }
}

#[test]
fn control_socket_lines_never_panic() {
    let config = PuppetFile::default_puppet(None).unwrap().puppet;
    let ctx = RequestContext::new(config, root().join("config/scenarios"));
    let lines = [
        r#"{"cmd":"estop"}"#,
        r#"{"cmd":"reset"}"#,
        r#"{"cmd":"status"}"#,
        r#"{"cmd":"set_motion","motion":{"kind":"walk","period_s":1.5,"stride":0.8}}"#,
        r#"{"cmd":"set_motion","motion":{"kind":"clip","loop":true,"keyframe":[{"t_s":0,"joints":{"l_elbow":[30]}},{"t_s":1,"joints":{"l_elbow":[60]}}]}}"#,
        r#"{"cmd":"add_hazard","hazard":{"name":"stove","kind":"heat","danger":0.8,"margin_m":0.02,"shape":"sphere","center":[0.2,1.0,0.3],"radius_m":0.05,"temperature_c":60}}"#,
        r#"{"cmd":"add_hazard","hazard":{"name":"b","kind":"sharp","danger":1,"shape":"box","center":[0,1,0.4],"half_extents_m":[0.1,0.1,0.1],"path":[{"t_s":0,"offset":[0,0,0]},{"t_s":2,"offset":[0,0,-0.2]}]}}"#,
        r#"{"cmd":"remove_hazard","name":"stove"}"#,
        r#"{"cmd":"trigger","behavior":"scratch","side":"left"}"#,
        r#"{"cmd":"shutdown"}"#,
    ];
    let mut parsed = 0;
    for (i, line) in lines.iter().enumerate() {
        parsed += mutate("socket", line, 300 + i as u64, 400, |t| {
            Command::parse(t).is_ok_and(|c| c.into_request(&ctx).is_ok())
        });
    }
    assert!(parsed > 0, "some mutants are still good commands");
}
