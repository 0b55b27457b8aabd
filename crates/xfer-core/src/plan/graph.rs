//! Expanding a spec into runs and evaluations, deduplicated by id, with the
//! dependency DAG between them (petgraph), and the stage entries that map
//! each `stage[bindings], seed` to its job. An edge says which checkpoint
//! of the upstream run the downstream job needs, so a fine-tune can start as
//! soon as its 10k checkpoint exists, not when the whole run ends.
use std::collections::{BTreeMap, BTreeSet, HashMap};

use petgraph::algo::toposort;
use petgraph::graph::{DiGraph, NodeIndex};

use super::job::{EvalSpec, Evaluated, JobId, ModelRef, RunSpec};
use crate::spec::model::{Range, Ref, Setting, Spec, StageJob, Subject};
use crate::spec::refs::{apply, binding_text, Binding};
use crate::spec::validate::{bindings, resolve as task_of};

/// A training run and the budget the plan needs from it.
#[derive(Clone, Debug)]
pub struct Run {
    pub id: JobId,
    pub spec: RunSpec,
    /// The longest budget any stage asks of this run.
    pub iterations: u64,
    /// Checkpoint cadence (the finest any stage asks for).
    pub checkpoint_every: u64,
    /// Iterations whose checkpoints other jobs use.
    pub needed: BTreeSet<u64>,
}

impl Run {
    /// Whether the run's schedule writes a checkpoint at `iteration`: its
    /// cadence, its budget and the iterations other jobs use. A checkpoint
    /// off the schedule was written where a run was stopped.
    pub fn schedules(&self, iteration: u64) -> bool {
        iteration % self.checkpoint_every.max(1) == 0
            || iteration == self.iterations
            || self.needed.contains(&iteration)
    }
}

/// An evaluation job.
#[derive(Clone, Debug)]
pub struct Evaluation {
    pub id: JobId,
    pub spec: EvalSpec,
}

/// A unit of work in the DAG.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Unit {
    Run(usize),
    Eval(usize),
}

/// One expanded stage job: `stage[bindings]` for one seed, and what serves it.
#[derive(Clone, Debug)]
pub struct Entry {
    pub stage: String,
    /// `var=value` pairs, comma-separated, in axis order ("" when none).
    pub bindings: String,
    /// The setting variables' values (`density` → `0.1`), in axis order: what `job_axes` stores.
    pub axes: Vec<(String, String)>,
    /// Those of `axes` that pick the run's checkpoint (a train stage's own
    /// `iterations`) rather than set the run: the run's other entries may not have them.
    pub picks: Vec<String>,
    pub seed: u64,
    pub job: JobId,
    /// For train entries: the iteration of the run that answers it.
    pub iteration: Option<u64>,
}

/// What a job needs of the run upstream of it: that run's checkpoint at
/// this iteration (the edge weight of the plan's graph).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Needs {
    pub iteration: u64,
}

/// The whole plan.
#[derive(Debug)]
pub struct Plan {
    pub runs: Vec<Run>,
    pub evals: Vec<Evaluation>,
    pub entries: Vec<Entry>,
    pub graph: DiGraph<Unit, Needs>,
    nodes: HashMap<Unit, NodeIndex>,
    /// Each job's entries (indices into `entries`, in order).
    by_job: HashMap<JobId, Vec<usize>>,
}

/// The stages in an order where each comes after the stages it refers to
/// (file order otherwise), so a stage may refer to one defined further down.
/// Validation has ruled out cycles and missing references.
fn stage_order(spec: &Spec) -> Vec<&crate::spec::model::Stage> {
    let index: HashMap<&str, usize> = spec
        .stages
        .iter()
        .enumerate()
        .map(|(i, s)| (s.name.as_str(), i))
        .collect();
    let mut graph = DiGraph::<usize, ()>::new();
    let nodes: Vec<NodeIndex> = (0..spec.stages.len()).map(|i| graph.add_node(i)).collect();
    for (i, stage) in spec.stages.iter().enumerate() {
        let r = match &stage.job {
            StageJob::Train(t) => t.init.as_ref(),
            StageJob::Evaluate(e) => e.subject.model(),
        };
        if let Some(&j) = r.and_then(|r| index.get(r.stage.as_str())) {
            graph.add_edge(nodes[j], nodes[i], ());
        }
    }
    // Kahn's algorithm, taking the earliest stage in the file among the ready ones.
    let mut indegree: Vec<usize> = nodes
        .iter()
        .map(|&n| {
            graph
                .neighbors_directed(n, petgraph::Direction::Incoming)
                .count()
        })
        .collect();
    let mut ready: BTreeSet<usize> = (0..nodes.len()).filter(|&i| indegree[i] == 0).collect();
    let mut out = Vec::new();
    while let Some(i) = ready.pop_first() {
        out.push(&spec.stages[i]);
        for n in graph.neighbors_directed(nodes[i], petgraph::Direction::Outgoing) {
            indegree[graph[n]] -= 1;
            if indegree[graph[n]] == 0 {
                ready.insert(graph[n]);
            }
        }
    }
    assert_eq!(
        out.len(),
        spec.stages.len(),
        "validation rules out cycles between stages"
    );
    out
}

impl Plan {
    /// Expands a validated spec. References resolve because validation checked them.
    pub fn build(spec: &Spec) -> Plan {
        let mut runs: Vec<Run> = Vec::new();
        let mut run_index: HashMap<JobId, usize> = HashMap::new();
        let mut evals: Vec<Evaluation> = Vec::new();
        let mut eval_index: HashMap<JobId, usize> = HashMap::new();
        let mut entries = Vec::new();
        // (stage, its variables' value keys, seed) → model served by that train entry.
        let mut models: HashMap<(String, Vec<String>, u64), ModelRef> = HashMap::new();
        let mut edges: Vec<(Unit, ModelRef)> = Vec::new();

        let resolve = |models: &HashMap<(String, Vec<String>, u64), ModelRef>,
                       r: &Ref,
                       b: &Binding,
                       seed: u64| {
            let key: Vec<String> = r.vars.iter().map(|v| b[v].key()).collect();
            let m = models
                .get(&(r.stage.clone(), key, seed))
                .expect("validated reference")
                .clone();
            ModelRef {
                run: m.run,
                iteration: r.iteration.unwrap_or(m.iteration),
            }
        };

        let stages = stage_order(spec);
        for &seed in &spec.seeds {
            for &stage in &stages {
                for b in bindings(stage) {
                    let text = binding_text(stage, &b);
                    let key: Vec<String> = stage.axes.iter().map(|a| b[&a.var].key()).collect();
                    let axes: Vec<(String, String)> = stage
                        .axes
                        .iter()
                        .filter(|a| matches!(a.range, Range::Setting { .. }))
                        .map(|a| (a.var.clone(), b[&a.var].key()))
                        .collect();
                    let picks: Vec<String> = stage
                        .axes
                        .iter()
                        .filter(|a| {
                            matches!(stage.job, StageJob::Train(_))
                                && matches!(
                                    a.range,
                                    Range::Setting {
                                        setting: Setting::Iterations,
                                        of: None,
                                        ..
                                    }
                                )
                        })
                        .map(|a| a.var.clone())
                        .collect();
                    match &stage.job {
                        StageJob::Train(t) => {
                            let init = t.init.as_ref().map(|r| resolve(&models, r, &b, seed));
                            let task = task_of(&t.task, &b);
                            let curve_on = if t.curve_on.is_empty() {
                                vec![task.clone()]
                            } else {
                                t.curve_on.iter().map(|e| task_of(e, &b)).collect()
                            };
                            let (sim, dqn, iterations) = apply(&b, &t.sim, &t.dqn, t.iterations)
                                .expect("validation applied every value");
                            let rs = RunSpec {
                                task,
                                curve_on,
                                sim,
                                dqn,
                                seed,
                                init: init.clone(),
                            };
                            let id = rs.id();
                            let i = *run_index.entry(id.clone()).or_insert_with(|| {
                                runs.push(Run {
                                    id: id.clone(),
                                    spec: rs,
                                    iterations: 0,
                                    checkpoint_every: u64::MAX,
                                    needed: BTreeSet::new(),
                                });
                                runs.len() - 1
                            });
                            let run = &mut runs[i];
                            run.iterations = run.iterations.max(iterations);
                            run.checkpoint_every = run.checkpoint_every.min(t.checkpoint_every);
                            run.needed.insert(iterations);
                            if let Some(m) = init {
                                let j = run_index[&m.run];
                                runs[j].needed.insert(m.iteration);
                                edges.push((Unit::Run(i), m));
                            }
                            models.insert(
                                (stage.name.clone(), key, seed),
                                ModelRef {
                                    run: id.clone(),
                                    iteration: iterations,
                                },
                            );
                            entries.push(Entry {
                                stage: stage.name.clone(),
                                bindings: text,
                                axes,
                                picks,
                                seed,
                                job: id,
                                iteration: Some(iterations),
                            });
                        }
                        StageJob::Evaluate(e) => {
                            let of = match &e.subject {
                                Subject::Model(r) => {
                                    let model = resolve(&models, r, &b, seed);
                                    let j = run_index[&model.run];
                                    runs[j].needed.insert(model.iteration);
                                    Evaluated::Model(model)
                                }
                                Subject::Policy(p) => Evaluated::Policy(*p),
                            };
                            let (sim, _, _) = apply(&b, &e.sim, &Default::default(), 0)
                                .expect("validation applied every value");
                            let es = EvalSpec {
                                of,
                                task: task_of(&e.task, &b),
                                sim,
                                episodes: e.episodes,
                                seed: e.seed,
                            };
                            let id = es.id();
                            let i = *eval_index.entry(id.clone()).or_insert_with(|| {
                                evals.push(Evaluation {
                                    id: id.clone(),
                                    spec: es.clone(),
                                });
                                evals.len() - 1
                            });
                            if let Some(m) = es.of.model() {
                                edges.push((Unit::Eval(i), m.clone()));
                            }
                            entries.push(Entry {
                                stage: stage.name.clone(),
                                bindings: text,
                                axes,
                                picks,
                                seed,
                                job: id,
                                iteration: None,
                            });
                        }
                    }
                }
            }
        }
        let mut graph = DiGraph::new();
        let mut nodes = HashMap::new();
        for i in 0..runs.len() {
            nodes.insert(Unit::Run(i), graph.add_node(Unit::Run(i)));
        }
        for i in 0..evals.len() {
            nodes.insert(Unit::Eval(i), graph.add_node(Unit::Eval(i)));
        }
        let mut seen = BTreeSet::new();
        for (unit, model) in edges {
            let up = nodes[&Unit::Run(run_index[&model.run])];
            if seen.insert((up, nodes[&unit])) {
                graph.add_edge(
                    up,
                    nodes[&unit],
                    Needs {
                        iteration: model.iteration,
                    },
                );
            }
        }
        Plan::new(runs, evals, entries, graph, nodes)
    }

    fn new(
        runs: Vec<Run>,
        evals: Vec<Evaluation>,
        entries: Vec<Entry>,
        graph: DiGraph<Unit, Needs>,
        nodes: HashMap<Unit, NodeIndex>,
    ) -> Plan {
        let mut by_job: HashMap<JobId, Vec<usize>> = HashMap::new();
        for (i, e) in entries.iter().enumerate() {
            by_job.entry(e.job.clone()).or_default().push(i);
        }
        Plan {
            runs,
            evals,
            entries,
            graph,
            nodes,
            by_job,
        }
    }

    /// The stage entries `job` serves, in plan order (a lookup, not a scan:
    /// a plan of 10 000 jobs labels each one).
    pub fn entries_of(&self, job: &JobId) -> impl Iterator<Item = &Entry> {
        self.by_job
            .get(job)
            .into_iter()
            .flatten()
            .map(|&i| &self.entries[i])
    }

    /// Each job's setting-axis values, as `job_axes` stores them. One run
    /// can serve several stage entries (a scratch run is also the
    /// pretraining lengths' checkpoints, `length: { iterations: [2000,
    /// 10000] }`). A setting's value is the run's, whichever entry names it
    /// (all of them share its settings); a value that picks a checkpoint
    /// (`Entry::picks`) is the run's only where every entry has it.
    pub fn job_axes(&self) -> BTreeMap<&JobId, Vec<(String, String)>> {
        let mut by_job: BTreeMap<&JobId, Vec<&Entry>> = BTreeMap::new();
        for en in &self.entries {
            by_job.entry(&en.job).or_default().push(en);
        }
        by_job
            .into_iter()
            .filter_map(|(job, entries)| {
                let mut axes: Vec<(String, String)> = Vec::new();
                for en in &entries {
                    for a in &en.axes {
                        let pick = en.picks.contains(&a.0);
                        let keep = !pick || entries.iter().all(|o| o.axes.contains(a));
                        if keep && !axes.iter().any(|x| x.0 == a.0) {
                            axes.push(a.clone());
                        }
                    }
                }
                (!axes.is_empty()).then_some((job, axes))
            })
            .collect()
    }

    /// The units in an order where every unit comes after what it needs.
    pub fn order(&self) -> Vec<Unit> {
        toposort(&self.graph, None)
            .expect("the spec's stage graph is acyclic")
            .into_iter()
            .map(|n| self.graph[n])
            .collect()
    }

    /// What `unit` waits for.
    pub fn upstream(&self, unit: Unit) -> Vec<Unit> {
        self.graph
            .neighbors_directed(self.nodes[&unit], petgraph::Direction::Incoming)
            .map(|n| self.graph[n])
            .collect()
    }

    pub fn unit_id(&self, unit: Unit) -> &JobId {
        match unit {
            Unit::Run(i) => &self.runs[i].id,
            Unit::Eval(i) => &self.evals[i].id,
        }
    }

    /// The plan as Graphviz `dot`.
    pub fn dot(&self) -> String {
        let mut s = String::from("digraph xfer {\n  rankdir=LR;\n");
        for n in self.graph.node_indices() {
            let label = match self.graph[n] {
                Unit::Run(i) => {
                    let r = &self.runs[i];
                    format!(
                        "train {} seed {}\\n{} it\\n{}",
                        r.spec.task, r.spec.seed, r.iterations, r.id
                    )
                }
                Unit::Eval(i) => {
                    let e = &self.evals[i];
                    format!("eval on {}\\n{}", e.spec.task, e.id)
                }
            };
            let shape = if matches!(self.graph[n], Unit::Run(_)) {
                "box"
            } else {
                "ellipse"
            };
            s.push_str(&format!(
                "  n{} [label=\"{label}\", shape={shape}];\n",
                n.index()
            ));
        }
        for e in self.graph.edge_indices() {
            let (a, b) = self.graph.edge_endpoints(e).expect("edge");
            s.push_str(&format!(
                "  n{} -> n{} [label=\"@{}\"];\n",
                a.index(),
                b.index(),
                self.graph[e].iteration
            ));
        }
        s.push_str("}\n");
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_schedules_its_cadence_its_budget_and_what_others_need() {
        use crate::rl::config::DqnConfig;
        use crate::sim::{SimParams, SumoTask, Task};
        let task = Task::Sumo(SumoTask::Right);
        let run = Run {
            id: JobId::new("r"),
            spec: RunSpec {
                curve_on: vec![task.clone()],
                task,
                sim: SimParams::default(),
                dqn: DqnConfig::default(),
                seed: 0,
                init: None,
            },
            iterations: 450,
            checkpoint_every: 100,
            needed: [30].into(),
        };
        let on: Vec<u64> = (1..=500).filter(|&i| run.schedules(i)).collect();
        assert_eq!(on, [30, 100, 200, 300, 400, 450, 500]);
    }

    /// A scratch run that is also two pretraining lengths' checkpoints holds
    /// no length; a setting's value is the run's, named by any entry.
    #[test]
    fn a_job_holds_the_axis_values_all_its_entries_agree_on() {
        let entry = |stage: &str, job: &str, axes: &[(&str, &str)]| Entry {
            stage: stage.into(),
            bindings: String::new(),
            picks: axes
                .iter()
                .filter(|(a, _)| *a == "length" && stage == "pretrain")
                .map(|(a, _)| a.to_string())
                .collect(),
            axes: axes
                .iter()
                .map(|(a, v)| (a.to_string(), v.to_string()))
                .collect(),
            seed: 0,
            job: JobId::new(job),
            iteration: None,
        };
        let plan = Plan::new(
            Vec::new(),
            Vec::new(),
            vec![
                entry("scratch", "r", &[("density", "0.1")]),
                entry("pretrain", "r", &[("density", "0.1"), ("length", "2000")]),
                entry("pretrain", "r", &[("density", "0.1"), ("length", "10000")]),
                entry("scratch", "q", &[]),
                entry("pretrain", "q", &[("length", "2000")]),
                entry("scratch", "s", &[("density", "0.2")]),
                entry("pretrain", "s", &[]),
                entry("finetune", "f", &[("length", "2000")]),
            ],
            DiGraph::new(),
            HashMap::new(),
        );
        let axes = plan.job_axes();
        assert_eq!(
            axes[&JobId::new("r")],
            [("density".to_string(), "0.1".to_string())]
        );
        assert!(!axes.contains_key(&JobId::new("q")));
        assert_eq!(
            axes[&JobId::new("s")],
            [("density".to_string(), "0.2".to_string())]
        );
        assert_eq!(
            axes[&JobId::new("f")],
            [("length".to_string(), "2000".to_string())]
        );
    }
}
