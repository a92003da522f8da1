//! Prioritised replay (Schaul et al. 2016, proportional variant), drawn by the host: a sum tree
//! over the replay ring's slots holds each slot's priority p = (|TD error| + eps)^alpha, 0 for
//! a slot that may not be drawn ([`Ring::valid_steps`]). A batch is drawn stratified (sample i
//! uniform in the i-th of B equal slices of the total), its importance weights are
//! (V P(i))^-beta over the batch's largest (V = the drawable slots), and the priorities of the
//! drawn slots are set from the per-sample losses an update reports
//! ([`crate::nn::Loss::td_error_of`]). A slot that becomes drawable gets the largest priority
//! an update has given so far (1 before the first), so that every new transition is drawn soon.
//!
//! Sums are f64 and every inner node is recomputed from its two children, so the tree depends
//! only on the leaves (no drift from running updates).

use super::replay::Ring;
use crate::nn::Loss;
use rand::RngExt;

/// The priorities of a replay ring's slots.
#[derive(Clone, Debug)]
pub struct Priorities {
    alpha: f32,
    eps: f32,
    /// Leaves (slots) at `[size, size + slots)`; node i holds the sum of nodes 2i and 2i + 1.
    tree: Vec<f64>,
    size: usize,
    slots: usize,
    /// Largest priority an update has given so far (that of new transitions; 1 before the
    /// first update).
    max_priority: Option<f64>,
    /// The drawable ring steps `(lo, hi)` the tree holds (None: none yet).
    drawable: Option<(u64, u64)>,
}

impl Priorities {
    /// No slot drawable yet; `slots` = the ring's rows x envs.
    pub fn new(slots: usize, alpha: f32, eps: f32) -> Self {
        let size = slots.next_power_of_two();
        Priorities { alpha, eps, tree: vec![0.0; 2 * size], size, slots, max_priority: None, drawable: None }
    }

    /// The priority of slot `slot`.
    pub fn get(&self, slot: usize) -> f64 {
        self.tree[self.size + slot]
    }

    /// Sum of every slot's priority.
    pub fn total(&self) -> f64 {
        self.tree[1]
    }

    fn set(&mut self, slot: usize, p: f64) {
        self.set_range(slot, 1, p);
    }

    /// Slots `first .. first + count` to priority `p`, then their ancestors level by level (a
    /// ring row is `envs` contiguous slots).
    fn set_range(&mut self, first: usize, count: usize, p: f64) {
        let (mut lo, mut hi) = (self.size + first, self.size + first + count - 1);
        self.tree[lo..=hi].fill(p);
        while lo > 1 {
            (lo, hi) = (lo / 2, hi / 2);
            for i in lo..=hi {
                self.tree[i] = self.tree[2 * i] + self.tree[2 * i + 1];
            }
        }
    }

    /// After `steps` ring steps: the steps that stopped being drawable get priority 0, those
    /// that became drawable the largest priority so far (the ring's [`Ring::valid_steps`];
    /// step k's slots are [`Ring::slot`]`(k, 0) ..` + envs).
    pub fn advance(&mut self, ring: &Ring, steps: u64) {
        let (now, before, max) = (ring.valid_steps(steps), self.drawable, self.max_priority.unwrap_or(1.0));
        let inside = |k: u64, r: Option<(u64, u64)>| r.is_some_and(|(lo, hi)| (lo..=hi).contains(&k));
        // zero first: a slot of a dropped step may be that of a new one (the ring wraps)
        if let Some((lo, hi)) = before {
            for k in (lo..=hi).filter(|&k| !inside(k, now)) {
                self.set_range(ring.slot(k, 0), ring.envs, 0.0);
            }
        }
        if let Some((lo, hi)) = now {
            for k in (lo..=hi).filter(|&k| !inside(k, before)) {
                self.set_range(ring.slot(k, 0), ring.envs, max);
            }
        }
        self.drawable = now;
    }

    /// The slot whose prefix-sum interval holds `u` (in [0, total)); a node whose right child
    /// sums to 0 is left by its left child, so a `u` rounded up to the total never ends on a
    /// slot of priority 0.
    fn find(&self, mut u: f64) -> usize {
        let mut i = 1;
        while i < self.size {
            let left = self.tree[2 * i];
            if u < left || self.tree[2 * i + 1] <= 0.0 {
                i *= 2;
            } else {
                u -= left;
                i = 2 * i + 1;
            }
        }
        i - self.size
    }

    /// `b` slots, stratified: the i-th uniform in the i-th of b equal slices of the total.
    /// None when no slot is drawable.
    pub fn draw(&self, rng: &mut impl rand::Rng, b: usize) -> Option<Vec<u32>> {
        let total = self.total();
        if total <= 0.0 || b == 0 {
            return None;
        }
        let slice = total / b as f64;
        Some((0..b).map(|i| self.find((i as f64 + rng.random::<f64>()) * slice) as u32).collect())
    }

    /// [`Priorities::draw`] with the batch's [`Priorities::weights`]: `b` slots and their
    /// importance weights at exponent `beta` with `drawable` slots in the ring.
    pub fn draw_weighted(&self, rng: &mut impl rand::Rng, b: usize, drawable: u64, beta: f32) -> Option<(Vec<u32>, Vec<f32>)> {
        let slots = self.draw(rng, b)?;
        let weight = self.weights(&slots, drawable, beta);
        Some((slots, weight))
    }

    /// Importance weights [B] of the drawn `slots` at exponent `beta`: (V P(slot))^-beta over
    /// the largest of the batch, V = `drawable` slots.
    pub fn weights(&self, slots: &[u32], drawable: u64, beta: f32) -> Vec<f32> {
        let total = self.total();
        let raw: Vec<f64> = slots.iter().map(|&s| (drawable as f64 * self.get(s as usize) / total).powf(-beta as f64)).collect();
        let max = raw.iter().cloned().fold(0.0f64, f64::max);
        raw.iter().map(|w| (w / max) as f32).collect()
    }

    /// Set the priorities of `slots` from their samples' `losses` [B] under `loss`. A slot
    /// that is no longer drawable (its step left the ring's window since it was drawn) keeps
    /// priority 0.
    pub fn update(&mut self, slots: &[u32], losses: &[f32], loss: Loss) {
        for (&slot, &l) in slots.iter().zip(losses) {
            let slot = slot as usize;
            if self.get(slot) <= 0.0 {
                continue;
            }
            let p = ((loss.td_error_of(l) + self.eps) as f64).powf(self.alpha as f64);
            self.max_priority = Some(self.max_priority.map_or(p, |m| m.max(p)));
            self.set(slot, p);
        }
    }

    /// Slots of the ring.
    pub fn slots(&self) -> usize {
        self.slots
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::LossKind;
    use rand::SeedableRng;

    fn ring() -> Ring {
        Ring { envs: 3, rows: 10, window: 2, n_step: 3, patch: 0, visits: 0, route: false }
    }

    /// The drawable slots of the ring after `steps` steps, brute force.
    fn drawable(r: &Ring, steps: u64) -> Vec<usize> {
        let mut v: Vec<usize> = match r.valid_steps(steps) {
            Some((lo, hi)) => (lo..=hi).flat_map(|k| (0..r.envs).map(move |e| r.slot(k, e))).collect(),
            None => Vec::new(),
        };
        v.sort();
        v
    }

    /// Slots with a priority are exactly the drawable ones, at every step as the ring wraps.
    #[test]
    fn priorities_follow_the_drawable_steps() {
        let r = ring();
        let mut p = Priorities::new(r.rows * r.envs, 0.6, 0.01);
        for steps in 1..40 {
            p.advance(&r, steps);
            let have: Vec<usize> = (0..p.slots()).filter(|&s| p.get(s) > 0.0).collect();
            assert_eq!(have, drawable(&r, steps), "after {steps} steps");
            let sum: f64 = (0..p.slots()).map(|s| p.get(s)).sum();
            assert!((p.total() - sum).abs() < 1e-12, "after {steps} steps: total {} against {sum}", p.total());
        }
    }

    /// Draws land only on drawable slots, with frequencies proportional to the priorities (a
    /// chi-square-like bound over 200000 draws), and the weights are (V P)^-beta over the max.
    #[test]
    fn draws_are_proportional_to_priority() {
        let r = ring();
        let mut p = Priorities::new(r.rows * r.envs, 1.0, 0.0);
        p.advance(&r, 12);
        let slots = drawable(&r, 12);
        // priorities 1, 2, 3, ... by the MSE loss of |d| = 1, 2, 3 ... (alpha 1, eps 0)
        let losses: Vec<f32> = (0..slots.len()).map(|i| ((i + 1) * (i + 1)) as f32).collect();
        let ids: Vec<u32> = slots.iter().map(|&s| s as u32).collect();
        p.update(&ids, &losses, LossKind::Mse.into());
        for (i, &s) in slots.iter().enumerate() {
            assert!((p.get(s) - (i + 1) as f64).abs() < 1e-5, "slot {s}: priority {}", p.get(s));
        }
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let mut count = vec![0usize; p.slots()];
        let draws = 200_000;
        for _ in 0..draws / 500 {
            for s in p.draw(&mut rng, 500).unwrap() {
                count[s as usize] += 1;
            }
        }
        let total = p.total();
        for (s, &n) in count.iter().enumerate() {
            let want = draws as f64 * p.get(s) / total;
            if want == 0.0 {
                assert_eq!(n, 0, "slot {s} has priority 0 but was drawn");
            } else {
                let sd = want.sqrt();
                assert!((n as f64 - want).abs() < 5.0 * sd, "slot {s}: {n} draws, {want:.0} expected");
            }
        }
        let w = p.weights(&ids, ids.len() as u64, 0.5);
        for (i, wi) in w.iter().enumerate() {
            // (V p_i / total)^-0.5 over that of the smallest priority (1)
            let want = ((i + 1) as f64).powf(-0.5);
            assert!((*wi as f64 - want).abs() < 1e-6, "weight {i}: {wi} against {want}");
        }
    }

    /// The update sets (|d| + eps)^alpha with |d| recovered from the loss of either kind, new
    /// drawable steps get the largest priority so far, and a slot that left the window stays 0.
    #[test]
    fn updates_and_new_steps() {
        let r = ring();
        let mut p = Priorities::new(r.rows * r.envs, 0.5, 0.1);
        p.advance(&r, 12);
        let slot = drawable(&r, 12)[0];
        for (kind, d) in [(LossKind::Mse, 3.0f32), (LossKind::Huber, 0.5), (LossKind::Huber, 4.0)] {
            let (l, _) = crate::nn::shared::loss_term(kind, d, 0.0f32, 1);
            p.update(&[slot as u32], &[l], kind.into());
            let want = ((d + 0.1) as f64).powf(0.5);
            assert!((p.get(slot) - want).abs() < 1e-6, "{kind:?} d = {d}: priority {} against {want}", p.get(slot));
        }
        // the largest so far, (3.0 + 0.1)^0.5 ... then (4.1)^0.5, goes to the newly drawable step
        p.advance(&r, 13);
        let new = r.slot(r.valid_steps(13).unwrap().1, 0);
        assert!((p.get(new) - 4.1f64.sqrt()).abs() < 1e-6, "new slot priority {}", p.get(new));
        // step lo of 12 is not drawable after 13 steps: an update does not bring it back
        let old = r.slot(r.valid_steps(12).unwrap().0, 1);
        assert_eq!(p.get(old), 0.0);
        p.update(&[old as u32], &[100.0], LossKind::Mse.into());
        assert_eq!(p.get(old), 0.0);
        // nothing drawable: no draw
        assert!(Priorities::new(30, 0.5, 0.1).draw(&mut rand::rngs::StdRng::seed_from_u64(0), 4).is_none());
    }
}
