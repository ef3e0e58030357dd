//! Calibration of a simulated puppet assembled with true offsets, directions and ranges of its
//! own, posed by a scripted hand between the prompts.

use std::time::Duration;

use super::*;
use crate::config::PuppetFile;
use crate::servo::sim::{SimBackend, SimOptions, sim_backend, sim_nominal};
use flinch_sim::{SharedSim, SimClock, Truth};

/// A hand that does what each prompt asks, on the simulator, knowing the truth.
struct Hand<'a> {
    shared: SharedSim,
    clock: SimClock,
    truths: &'a [(u8, Truth)],
    prompts: Vec<String>,
    /// Degrees of true joint angle the hand moves for "positive direction" (negative: a
    /// careless hand moving the wrong way is not what this checks).
    positive_deg: f64,
}

impl Hand<'_> {
    fn id_in(prompt: &str) -> u8 {
        let at = prompt.find("(servo ").expect("a servo prompt") + 7;
        prompt[at..].split(')').next().unwrap().parse().unwrap()
    }

    fn truth(&self, id: u8) -> Truth {
        self.truths.iter().find(|(i, _)| *i == id).unwrap().1
    }

    fn to(&self, id: u8, deg: f64) {
        self.shared.lock().move_joint_by_hand(id, deg).unwrap();
        self.clock.advance(Duration::from_millis(20));
        self.shared.lock().advance_to(self.clock.now());
    }
}

impl Operator for Hand<'_> {
    fn ask(&mut self, prompt: &str) -> io::Result<String> {
        self.prompts.push(prompt.to_owned());
        if prompt.contains("positive direction") {
            self.to(Self::id_in(prompt), self.positive_deg);
        }
        // At "pose the puppet at its rest pose" it already stands there: the simulator starts
        // an assembled puppet at its true rest.
        Ok(String::new())
    }

    fn ask_while(
        &mut self,
        prompt: &str,
        sample: &mut dyn FnMut() -> Result<(), BusError>,
    ) -> io::Result<String> {
        self.prompts.push(prompt.to_owned());
        let id = Self::id_in(prompt);
        let t = self.truth(id);
        // Through the whole range: to each hard stop and back to rest, sampled on the way.
        for k in 0..=20 {
            self.to(id, t.max_deg * f64::from(k) / 20.0);
            sample().unwrap();
        }
        for k in 0..=40 {
            self.to(id, t.max_deg + (t.min_deg - t.max_deg) * f64::from(k) / 40.0);
            sample().unwrap();
        }
        self.to(id, 0.0);
        sample().unwrap();
        Ok(String::new())
    }
}

fn hand<'a>(sim: &SimBackend, truths: &'a [(u8, Truth)]) -> Hand<'a> {
    Hand {
        shared: sim.sim.clone(),
        clock: sim.clock.clone(),
        truths,
        prompts: Vec::new(),
        positive_deg: 12.0,
    }
}

fn assembled(seed: u64) -> (Puppet, Vec<(u8, Truth)>, SimBackend) {
    let file = PuppetFile::default_puppet(None).unwrap();
    let truths = flinch_sim::truth::random_truths(seed, &sim_nominal(&file.puppet.servos));
    let options = SimOptions { truths: truths.clone(), ..SimOptions::default() };
    let sim = sim_backend(&file.puppet.servos, &file.settings.buses[0], &options).unwrap();
    (file.puppet, truths, sim)
}

#[test]
fn calibration_recovers_true_offsets_signs_and_ranges() {
    for seed in [1, 2, 3] {
        let (puppet, truths, mut sim) = assembled(seed);
        let options = CalibrateOptions::default();
        let mut hand = hand(&sim, &truths);
        let calibration = calibrate(&mut sim.bus, &puppet, &mut hand, &options).unwrap();
        assert_eq!(calibration.len(), puppet.servos.len());
        let mut signs_differ = 0;
        for (c, s) in calibration.iter().zip(&puppet.servos) {
            let t = truths.iter().find(|(id, _)| *id == c.id).unwrap().1;
            assert_eq!(c.id, s.id);
            assert!(
                (c.offset_ticks - t.offset_ticks).abs() <= 1,
                "seed {seed} servo {}: offset {} vs {}",
                c.id,
                c.offset_ticks,
                t.offset_ticks
            );
            assert_eq!(c.sign, t.sign, "seed {seed} servo {}", c.id);
            // Within the margin inside the true range (and the 0.1° rounding, a tick).
            let tick = s.rad_per_tick().to_degrees();
            // (A joint whose rest is at a stop keeps that limit at rest.)
            let (low, high) =
                ((t.min_deg + options.margin_deg).min(0.0), (t.max_deg - options.margin_deg).max(0.0));
            for (got, stop) in [(c.min_deg, low), (c.max_deg, high)] {
                assert!(
                    (got - stop).abs() <= 0.1 + 2.0 * tick,
                    "seed {seed} servo {}: limit {got} vs {stop}",
                    c.id
                );
            }
            signs_differ += usize::from(c.sign != s.sign);
        }
        assert!(signs_differ > 0, "seed {seed}: the truth flipped some directions");
    }
}

#[test]
fn the_rewrite_keeps_every_line_but_the_calibrated_values_and_the_diff_shows_them() {
    let (puppet, truths, mut sim) = assembled(9);
    let mut hand = hand(&sim, &truths);
    let calibration = calibrate(&mut sim.bus, &puppet, &mut hand, &CalibrateOptions::default()).unwrap();
    let old = crate::config::DEFAULT_PUPPET_TOML;
    let new = rewrite(old, &calibration).unwrap();
    assert_eq!(old.lines().count(), new.lines().count());
    let keys = ["offset_ticks", "sign", "min_deg", "max_deg"];
    for (a, b) in old.lines().zip(new.lines()) {
        if a != b {
            let key = a.split('=').next().unwrap().trim();
            assert!(keys.contains(&key), "{a:?} became {b:?}");
            // A comment after the value stays.
            assert_eq!(a.find('#').map(|i| &a[i..]), b.find('#').map(|i| &b[i..]));
        }
    }
    // It loads with exactly the calibration.
    let base = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
    let file = PuppetFile::parse(&new, std::path::Path::new("calibrated.toml"), &base, None).unwrap();
    for (s, c) in file.puppet.servos.iter().zip(&calibration) {
        assert_eq!((s.id, s.offset_ticks, s.sign), (c.id, c.offset_ticks, c.sign));
        assert!(
            (s.min_rad.to_degrees() - c.min_deg).abs() < 1e-9
                && (s.max_rad.to_degrees() - c.max_deg).abs() < 1e-9
        );
    }
    let d = diff_text("puppet.toml", old, &new);
    let changed = old.lines().zip(new.lines()).filter(|(a, b)| a != b).count();
    assert!(changed > 23, "offsets of 23 servos at least: {changed}");
    assert_eq!(d.matches("\n@@ ").count() + usize::from(d.starts_with("@@ ")), changed, "{d}");
    assert!(d.starts_with("--- puppet.toml\n+++ puppet.toml (calibrated)\n"));
}
