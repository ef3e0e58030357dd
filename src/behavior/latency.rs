//! How long after contact a withdrawal starts: fixed, or a "human" preset that depends on what
//! was touched and where (the figures and their sources below).
//!
//! - Sharp, electric, impact and other pain-like contacts: the arm withdrawal reflex onset,
//!   74 ms (Liebermann & Defrin 2009, unaware subjects).
//! - Heat is withdrawn from only once it is felt: median detection 1100 ms at 39 °C, falling
//!   linearly to 700 ms on glabrous skin (palm, sole) and 400 ms on hairy skin (forearm, arm,
//!   leg) at 51 °C (Campbell & LaMotte 1983); cooler surfaces are felt at the 39 °C figure, hotter
//!   ones no sooner than the 51 °C one, and never sooner than the spinal onset.

use crate::proximity::HazardKind;
use crate::skeleton::Segment;

/// Arm withdrawal reflex onset for a painful stimulus, unaware subjects, ms.
pub const PAIN_ONSET_MS: f64 = 74.0;
/// Heat detection latency at 39 °C, ms (both skin types).
pub const HEAT_DETECTION_39C_MS: f64 = 1100.0;
/// Heat detection latency at 51 °C on glabrous skin, ms.
pub const HEAT_DETECTION_51C_GLABROUS_MS: f64 = 700.0;
/// Heat detection latency at 51 °C on hairy skin, ms.
pub const HEAT_DETECTION_51C_HAIRY_MS: f64 = 400.0;
/// Surface temperature assumed for a heat hazard that gives none, °C.
pub const DEFAULT_HEAT_C: f64 = 45.0;

/// The reflex latency setting of a scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Latency {
    /// A fixed delay in ms (0 = as fast as the hardware).
    Fixed(f64),
    /// Depends on the hazard's kind and temperature and on the skin touched.
    Human,
}

/// Whether a segment's skin is glabrous (hairless: palm, sole) for heat detection.
#[must_use]
pub fn is_glabrous(segment: Segment) -> bool {
    matches!(
        segment,
        Segment::LHand
            | Segment::RHand
            | Segment::LHindfoot
            | Segment::RHindfoot
            | Segment::LMiddistal
            | Segment::RMiddistal
    )
}

/// Delay from contact to the start of the withdrawal, ms.
#[must_use]
pub fn latency_ms(setting: Latency, kind: HazardKind, temperature_c: Option<f64>, segment: Segment) -> f64 {
    match setting {
        Latency::Fixed(ms) => ms.max(0.0),
        Latency::Human => match kind {
            HazardKind::Heat => {
                let t = temperature_c.unwrap_or(DEFAULT_HEAT_C).clamp(39.0, 51.0);
                let hot = if is_glabrous(segment) {
                    HEAT_DETECTION_51C_GLABROUS_MS
                } else {
                    HEAT_DETECTION_51C_HAIRY_MS
                };
                let u = (t - 39.0) / 12.0;
                (HEAT_DETECTION_39C_MS + (hot - HEAT_DETECTION_39C_MS) * u).max(PAIN_ONSET_MS)
            }
            HazardKind::Sharp
            | HazardKind::Electric
            | HazardKind::Impact
            | HazardKind::Cold
            | HazardKind::Other => PAIN_ONSET_MS,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn human_latency_follows_the_reference_figures() {
        let h = Latency::Human;
        assert_eq!(latency_ms(h, HazardKind::Sharp, None, Segment::RHand), 74.0);
        assert_eq!(latency_ms(h, HazardKind::Heat, Some(39.0), Segment::RHand), 1100.0);
        assert_eq!(latency_ms(h, HazardKind::Heat, Some(51.0), Segment::RHand), 700.0);
        assert_eq!(latency_ms(h, HazardKind::Heat, Some(51.0), Segment::RForearm), 400.0);
        // Halfway in temperature, halfway in latency.
        assert!((latency_ms(h, HazardKind::Heat, Some(45.0), Segment::LForearm) - 750.0).abs() < 1e-9);
        // Out of the measured range: clamped, hotter never slower.
        assert_eq!(latency_ms(h, HazardKind::Heat, Some(90.0), Segment::LHand), 700.0);
        assert_eq!(latency_ms(h, HazardKind::Heat, Some(30.0), Segment::LHand), 1100.0);
        assert!(
            latency_ms(h, HazardKind::Heat, Some(48.0), Segment::LHand)
                < latency_ms(h, HazardKind::Heat, Some(42.0), Segment::LHand)
        );
        assert_eq!(latency_ms(Latency::Fixed(0.0), HazardKind::Heat, None, Segment::LHand), 0.0);
        assert_eq!(latency_ms(Latency::Fixed(-5.0), HazardKind::Heat, None, Segment::LHand), 0.0);
    }
}
