//! The run's hazards as the control socket changes them: kept, changed and built into a
//! [`HazardSet`] on the socket's threads, then handed to the loop ready to swap in.
//!
//! `add_hazard`, `move_hazard` and `remove_hazard` are applied here, under one lock, in the
//! order they arrive; each publishes a complete new set (every change so far), replacing one the
//! loop has not taken yet, so the loop only ever takes the newest — one pointer swap per cycle
//! at most, whatever the command rate. The set it gives back is dropped here, off the loop.
//! Ids are this world's: the scenario's hazards are 0, 1, … in file order, as the loop's
//! own model numbers them.

use std::sync::{Mutex, MutexGuard, PoisonError, TryLockError};

use glam::DVec3;

use crate::proximity::{Hazard, HazardId, HazardSet, MAX_HAZARDS};

/// Why `add_hazard` was refused: the name is taken.
pub const DUPLICATE: &str = "a hazard of that name exists";
/// Why `move_hazard` or `remove_hazard` was refused: no hazard has that name.
pub const UNKNOWN: &str = "no such hazard";
/// Why `add_hazard` was refused: the run already holds the most hazards it can (256).
pub const FULL: &str = "the run has 256 hazards, the most it can hold: remove one first";

struct Mirror {
    hazards: Vec<(HazardId, Hazard)>,
    next_id: u32,
    /// Traversal entries the body's meshes need (sizing each set's stack).
    body_stack: usize,
}

#[derive(Default)]
struct Mailbox {
    /// The newest set, not yet taken by the loop.
    next: Option<Box<HazardSet>>,
    /// The set the loop swapped out, waiting to be dropped here.
    retired: Option<Box<HazardSet>>,
}

/// The hazards shared by the control socket (which changes them) and the loop (which takes
/// each new set).
pub struct HazardWorld {
    mirror: Mutex<Mirror>,
    mailbox: Mutex<Mailbox>,
}

impl std::fmt::Debug for HazardWorld {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HazardWorld").field("hazards", &self.mirror().hazards.len()).finish()
    }
}

impl HazardWorld {
    /// A world holding `hazards` (ids 0, 1, … in this order) for a body whose meshes need
    /// `body_stack` traversal entries.
    #[must_use]
    pub fn new(hazards: Vec<Hazard>, body_stack: usize) -> HazardWorld {
        let next_id = u32::try_from(hazards.len()).unwrap_or(u32::MAX);
        let hazards = hazards.into_iter().enumerate().map(|(i, h)| (HazardId(i as u32), h)).collect();
        HazardWorld {
            mirror: Mutex::new(Mirror { hazards, next_id, body_stack }),
            mailbox: Mutex::new(Mailbox::default()),
        }
    }

    fn mirror(&self) -> MutexGuard<'_, Mirror> {
        // The mirror is replaced only whole at the end of each change: never half-updated.
        self.mirror.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Adds a hazard.
    pub fn add(&self, hazard: Hazard) -> Result<(), &'static str> {
        let mut m = self.mirror();
        if m.hazards.iter().any(|(_, h)| h.name == hazard.name) {
            return Err(DUPLICATE);
        }
        if m.hazards.len() >= MAX_HAZARDS {
            return Err(FULL);
        }
        let id = HazardId(m.next_id);
        m.next_id += 1;
        m.hazards.push((id, hazard));
        self.publish(&m);
        Ok(())
    }

    /// Moves a hazard's reference point to `position` (it stops following its path).
    pub fn move_to(&self, name: &str, position: DVec3) -> Result<(), &'static str> {
        let mut m = self.mirror();
        let Some((_, h)) = m.hazards.iter_mut().find(|(_, h)| h.name == name) else {
            return Err(UNKNOWN);
        };
        h.move_to(position);
        self.publish(&m);
        Ok(())
    }

    /// Removes a hazard.
    pub fn remove(&self, name: &str) -> Result<(), &'static str> {
        let mut m = self.mirror();
        let Some(i) = m.hazards.iter().position(|(_, h)| h.name == name) else {
            return Err(UNKNOWN);
        };
        m.hazards.remove(i);
        self.publish(&m);
        Ok(())
    }

    /// How many hazards there are now.
    #[must_use]
    pub fn len(&self) -> usize {
        self.mirror().hazards.len()
    }

    /// Whether there are no hazards now.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Builds the set of `m` and leaves it for the loop; what it replaces, and what the loop
    /// gave back, are dropped here.
    fn publish(&self, m: &Mirror) {
        let set = Box::new(HazardSet::build(m.hazards.clone(), m.body_stack));
        let (stale, retired) = {
            let mut mail = self.mailbox.lock().unwrap_or_else(PoisonError::into_inner);
            (mail.next.replace(set), mail.retired.take())
        };
        drop((stale, retired));
    }

    /// For the loop: the newest set published since it last took one. Never blocks: when the
    /// socket is storing one just now, the next cycle takes it.
    pub fn take(&self) -> Option<Box<HazardSet>> {
        match self.mailbox.try_lock() {
            Ok(mut mail) => mail.next.take(),
            Err(TryLockError::Poisoned(p)) => p.into_inner().next.take(),
            Err(TryLockError::WouldBlock) => None,
        }
    }

    /// For the loop: hands back the set it swapped out, to be dropped off the loop. Never
    /// blocks; gives the set back when the mailbox is busy or still holds one (try again).
    pub fn retire(&self, old: Box<HazardSet>) -> Result<(), Box<HazardSet>> {
        let mut mail = match self.mailbox.try_lock() {
            Ok(mail) => mail,
            Err(TryLockError::Poisoned(p)) => p.into_inner(),
            Err(TryLockError::WouldBlock) => return Err(old),
        };
        if mail.retired.is_some() {
            return Err(old);
        }
        mail.retired = Some(old);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proximity::HazardKind;
    use crate::proximity::HazardShape;
    use crate::proximity::distance::Sphere;

    fn ball(name: &str, x: f64) -> Hazard {
        let shape = HazardShape::Sphere(Sphere { center: DVec3::new(x, 1.0, 0.3), radius_m: 0.05 });
        Hazard::new(name, HazardKind::Heat, 0.5, 0.02, shape)
    }

    fn names(set: &HazardSet) -> Vec<(u32, String)> {
        set.hazards().map(|(id, h)| (id.0, h.name.clone())).collect()
    }

    #[test]
    fn the_loop_takes_only_the_newest_complete_set() {
        let world = HazardWorld::new(vec![ball("kettle", 0.3)], 0);
        assert!(world.take().is_none(), "nothing published yet");
        world.add(ball("stove", 0.5)).unwrap();
        world.add(ball("iron", 0.7)).unwrap();
        world.remove("kettle").unwrap();
        world.move_to("iron", DVec3::new(0.0, 0.5, 0.5)).unwrap();
        let set = world.take().expect("a set");
        assert_eq!(names(&set), [(1, "stove".to_owned()), (2, "iron".to_owned())]);
        assert!(world.take().is_none(), "taken once");
        let (_, iron) = set.hazards().nth(1).unwrap();
        assert_eq!(iron.shape.reference_point() + iron.offset_at(0.0), DVec3::new(0.0, 0.5, 0.5));
        // Refusals change nothing and publish nothing.
        assert_eq!(world.add(ball("stove", 0.1)), Err(DUPLICATE));
        assert_eq!(world.remove("kettle"), Err(UNKNOWN));
        assert_eq!(world.move_to("nothing", DVec3::ZERO), Err(UNKNOWN));
        assert!(world.take().is_none());
        // The old set goes back; the mailbox takes one at a time.
        world.retire(set).unwrap();
        assert!(world.retire(Box::default()).is_err());
        world.add(ball("fan", 0.9)).unwrap();
        assert!(world.retire(Box::default()).is_ok(), "publishing emptied it");
    }

    #[test]
    fn at_most_max_hazards() {
        let world = HazardWorld::new(Vec::new(), 0);
        for k in 0..MAX_HAZARDS {
            world.add(ball(&format!("h{k}"), 0.001 * k as f64)).unwrap();
        }
        assert_eq!(world.add(ball("one more", 0.0)), Err(FULL));
        assert!(FULL.contains(&MAX_HAZARDS.to_string()), "{FULL}");
        assert_eq!(world.len(), MAX_HAZARDS);
        world.remove("h0").unwrap();
        world.add(ball("one more", 0.0)).unwrap();
    }
}
