//! HAnim 2.0 joint names, their 1.x/200x aliases, LOA and default centres (ISO/IEC 19774-1:2019,
//! via the X3D Unified Object Model 4.0 table in `names_table.rs`).

use super::names_table::JOINTS;

/// One HAnim 2.0 joint of the full hierarchy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointInfo {
    /// Canonical HAnim 2.0 name.
    pub name: &'static str,
    /// Level of articulation at which the joint first appears (0–4).
    pub loa: u8,
    /// Parent in the full HAnim 2.0 hierarchy.
    pub parent: Option<&'static str>,
    /// Other spellings accepted on input (H-Anim 1.1 / 200x names, variants seen in files).
    pub aliases: &'static [&'static str],
    /// Default centre in metres, where the standard gives one.
    pub default_center: Option<[f64; 3]>,
}

/// Every joint of the HAnim 2.0 hierarchy.
#[must_use]
pub fn all_joints() -> &'static [JointInfo] {
    &JOINTS
}

/// Resolves a joint name as spelled in a file or config (canonical or alias) to its HAnim 2.0
/// entry. Names are case-sensitive, as in the standard.
#[must_use]
pub fn resolve(name: &str) -> Option<&'static JointInfo> {
    JOINTS.iter().find(|j| j.name == name).or_else(|| JOINTS.iter().find(|j| j.aliases.contains(&name)))
}

/// The canonical HAnim 2.0 name for `name`, if it is a known joint name or alias.
#[must_use]
pub fn canonical(name: &str) -> Option<&'static str> {
    resolve(name).map(|j| j.name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn aliases_resolve_to_hanim2_names() {
        for (alias, canonical_name) in [
            ("HumanoidRoot", "humanoid_root"),
            ("humanoid_root", "humanoid_root"),
            ("l_ankle", "l_talocrural"),
            ("r_ankle", "r_talocrural"),
            ("l_wrist", "l_radiocarpal"),
            ("r_wrist", "r_radiocarpal"),
            ("l_midtarsal", "l_metatarsophalangeal_2"),
            ("l_metatarsophalangeal", "l_metatarsophalangeal_2"),
            ("l_metatarsophalangeal_", "l_metatarsophalangeal_2"),
            ("r_midtarsal", "r_metatarsophalangeal_2"),
            ("l_subtalar", "l_tarsometatarsal_2"),
            ("r_metatarsal", "r_tarsal_distal_interphalangeal_2"),
            ("l_metatarsal", "l_tarsal_distal_interphalangeal_2"),
            ("l_thumb1", "l_carpometacarpal_1"),
            ("vl1", "vl1"),
            ("vc4", "vc4"),
        ] {
            assert_eq!(canonical(alias), Some(canonical_name), "{alias}");
        }
        assert_eq!(canonical("l_ancle"), None);
        assert_eq!(canonical("L_ANKLE"), None);
    }

    #[test]
    fn table_is_consistent() {
        assert_eq!(JOINTS.len(), 146);
        for j in &JOINTS {
            if let Some(p) = j.parent {
                assert!(JOINTS.iter().any(|k| k.name == p), "{} has unknown parent {p}", j.name);
            }
            for a in j.aliases {
                assert_eq!(resolve(a).map(|k| k.name), Some(j.name), "alias {a} is ambiguous");
            }
        }
        let loa1 = JOINTS.iter().filter(|j| j.loa <= 1).count();
        assert_eq!(loa1, 18);
        assert_eq!(resolve("l_talocrural").unwrap().default_center, Some([0.1101, 0.0656, -0.0736]));
    }
}
