//! Where a training run's next attempt starts, and which checkpoints it
//! loads on the way: the one decision both the planner (`xfer plan` says
//! what a rerun will do) and the trainer (which follows it) take.
//!
//! Training is deterministic and a checkpoint holds every piece of state, so
//! the weights at iteration N are the same whichever checkpoint below N a run
//! continues from. A run therefore continues from the newest intact
//! checkpoint at or below the first thing it has to make: a checkpoint other
//! jobs need that is missing or does not verify (a spec edit may ask for one
//! a finished run never wrote; a file may be deleted or damaged), else its
//! final checkpoint. Once that is made, it jumps ahead to the newest intact
//! checkpoint at or below the next thing to make, and so on: it never trains
//! through a stretch whose end it already has, and never rewrites an intact
//! checkpoint that other jobs may have used.
use std::collections::BTreeSet;
use std::path::Path;

use crate::rl::checkpoint_file;

/// Which checkpoint to load, and when.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Jump {
    /// Load it once the run has made its checkpoint at this iteration
    /// (`None`: before training starts).
    pub after: Option<u64>,
    /// The checkpoint loaded.
    pub load: u64,
}

/// The way an attempt goes.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Route {
    /// Needed checkpoints (at most the budget) that are missing or do not
    /// verify, ascending: the attempt makes each of them.
    pub missing: Vec<u64>,
    /// The checkpoints it loads, in order.
    pub jumps: Vec<Jump>,
    /// The iterations it trains in all.
    pub trains: u64,
}

impl Route {
    /// The iteration the attempt starts from (0: from scratch).
    pub fn start(&self) -> u64 {
        self.jumps
            .first()
            .filter(|j| j.after.is_none())
            .map_or(0, |j| j.load)
    }

    /// The checkpoint to load once the checkpoint at `made` is written, if any.
    pub fn after(&self, made: u64) -> Option<u64> {
        self.jumps
            .iter()
            .find(|j| j.after == Some(made))
            .map(|j| j.load)
    }
}

/// The route of a run with budget `budget` whose checkpoints at `needed`
/// are used by other jobs (or by the run itself: its budget), given the
/// iterations of the checkpoint files in its folder (`on_disk`, any order)
/// and a test of whether one verifies (`intact`; called at most once per
/// file, only for files the route might use).
pub fn route(
    budget: u64,
    needed: &BTreeSet<u64>,
    on_disk: &[u64],
    mut intact: impl FnMut(u64) -> bool,
) -> Route {
    let mut files: Vec<u64> = on_disk
        .iter()
        .copied()
        .filter(|&i| i > 0 && i <= budget)
        .collect();
    files.sort_unstable();
    files.dedup();
    let mut known: Vec<Option<bool>> = vec![None; files.len()];
    let mut check = |k: usize| *known[k].get_or_insert_with(|| intact(files[k]));
    let missing: Vec<u64> = needed
        .iter()
        .copied()
        .filter(|&n| n > 0 && n <= budget)
        .filter(|n| files.binary_search(n).map_or(true, |k| !check(k)))
        .collect();
    let mut r = Route {
        missing: missing.clone(),
        jumps: Vec::new(),
        trains: 0,
    };
    let mut at: Option<u64> = None;
    loop {
        let position = at.unwrap_or(0);
        let target = missing
            .iter()
            .copied()
            .find(|&m| m > position)
            .unwrap_or(budget);
        // The newest intact file after where the run stands and at or below its target.
        let from = (0..files.len())
            .rev()
            .filter(|&k| files[k] > position && files[k] <= target)
            .find(|&k| check(k))
            .map(|k| files[k]);
        if let Some(load) = from {
            r.jumps.push(Jump { after: at, load });
        }
        r.trains += target - from.unwrap_or(position);
        if target >= budget {
            return r;
        }
        at = Some(target);
    }
}

/// `route` over the checkpoint files in a run's folder `out`: the newest one
/// that verifies at or below the first checkpoint it must make (one other
/// jobs need that is missing or damaged, else its final one), and after
/// making each, the newest intact one at or below the next. Training is
/// prefix-consistent, so what it makes again is made exactly, and what it
/// has is neither trained through again nor rewritten.
pub fn route_in(out: &Path, iterations: u64, needed: &BTreeSet<u64>) -> Route {
    let on_disk: Vec<u64> = checkpoint_file::list(out)
        .into_iter()
        .map(|(it, _)| it)
        .collect();
    route(iterations, needed, &on_disk, |it| {
        checkpoint_file::verify(&checkpoint_file::path(out, it)).is_ok()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn needed(v: &[u64]) -> BTreeSet<u64> {
        v.iter().copied().collect()
    }

    fn jumps(r: &Route) -> Vec<(Option<u64>, u64)> {
        r.jumps.iter().map(|j| (j.after, j.load)).collect()
    }

    #[test]
    fn a_plain_resume_continues_from_the_newest_checkpoint_at_or_below_the_budget() {
        let r = route(40, &needed(&[20, 40]), &[20, 30], |_| true);
        assert_eq!(
            (r.missing.clone(), jumps(&r), r.trains, r.start()),
            (vec![40], vec![(None, 30)], 10, 30)
        );
        let fresh = route(40, &needed(&[20, 40]), &[], |_| true);
        assert_eq!(
            (
                fresh.missing.clone(),
                jumps(&fresh),
                fresh.trains,
                fresh.start()
            ),
            (vec![20, 40], vec![], 40, 0)
        );
        // Files past the budget (a budget lowered since) are not candidates.
        let r = route(40, &needed(&[40]), &[20, 60], |_| true);
        assert_eq!(jumps(&r), [(None, 20)]);
    }

    #[test]
    fn a_finished_run_asked_for_a_checkpoint_it_never_wrote_makes_only_that_stretch() {
        // Checkpoints every 20 of 40; an edited spec asks for @10 and @30.
        let r = route(40, &needed(&[10, 30, 40]), &[20, 40], |_| true);
        assert_eq!(r.missing, [10, 30]);
        assert_eq!(
            jumps(&r),
            [(Some(10), 20), (Some(30), 40)],
            "from scratch to 10, then 20 to 30, then the final one as it is"
        );
        assert_eq!(
            (r.trains, r.start(), r.after(10), r.after(30), r.after(20)),
            (20, 0, Some(20), Some(40), None)
        );
        // A run that was interrupted past the new point: from below it, then back to where it was.
        let r = route(40, &needed(&[10, 40]), &[20, 30], |_| true);
        assert_eq!((jumps(&r), r.trains), (vec![(Some(10), 30)], 20));
    }

    #[test]
    fn a_checkpoint_that_does_not_verify_is_made_again_from_the_newest_one_that_does() {
        // The final checkpoint on record is corrupt.
        let r = route(40, &needed(&[20, 40]), &[20, 40], |i| i != 40);
        assert_eq!(
            (r.missing.clone(), jumps(&r), r.trains),
            (vec![40], vec![(None, 20)], 20)
        );
        // Two damaged files in a row: back to the newest intact one.
        let r = route(60, &needed(&[60]), &[20, 40, 60], |i| i == 20);
        assert_eq!((jumps(&r), r.trains), (vec![(None, 20)], 40));
        // A damaged needed checkpoint is made again, and the intact final one kept.
        let r = route(40, &needed(&[20, 40]), &[10, 20, 40], |i| i != 20);
        assert_eq!(
            (r.missing.clone(), jumps(&r), r.trains),
            (vec![20], vec![(None, 10), (Some(20), 40)], 10)
        );
        // Nothing verifies: from scratch.
        let r = route(40, &needed(&[40]), &[20, 40], |_| false);
        assert_eq!((jumps(&r), r.trains), (Vec::new(), 40));
    }

    #[test]
    fn a_complete_run_routes_straight_to_its_final_checkpoint() {
        let r = route(40, &needed(&[20, 40]), &[20, 40], |_| true);
        assert_eq!(
            (r.missing.clone(), jumps(&r), r.trains),
            (vec![], vec![(None, 40)], 0)
        );
    }

    #[test]
    fn each_file_is_verified_at_most_once_and_only_where_the_route_may_go() {
        let mut asked = Vec::new();
        let r = route(
            100,
            &needed(&[50, 100]),
            &[10, 20, 30, 40, 50, 60, 70, 80, 90, 100],
            |i| {
                asked.push(i);
                i != 100
            },
        );
        assert_eq!(jumps(&r), [(None, 90)]);
        assert_eq!(
            asked,
            [50, 100, 90],
            "the needed files, then the newest candidate below the budget"
        );
    }
}
