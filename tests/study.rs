//! The study over a toy plan: shards + merge equal one process byte for byte (without
//! timing), parts that do not form one study are refused, seed roles must be disjoint, and a
//! failed run is carried into the merged list of failures.

use std::path::{Path, PathBuf};

use infotwin::batch::FailurePolicy;
use infotwin::fit::{Labels, Recording};
use infotwin::study::{
    self, toy_spec, Adapt, AdaptOutcome, Fault, Features, MergeError, Outcome, Plan, PlantProtocol,
    Protocol, Recorded, SeedError, SeedRoles, Settings, Shard, Spec, StudyError, TrainSeeds,
};
use infotwin::twin::Twin;

mod common;
use common::Rng;

const DT: f64 = 0.1;
const CYCLES: usize = 1000;
const ONSET_S: f64 = 50.0;

/// A first-order plant `x' = 0.9 x + b u + w` held at 0 by `u = −k x`: inputs `[x, x − x̂]`
/// (error and one-step residual), action `[u]`, innovation `w / σ`. Faults: `gain` (b falls),
/// `bias` (a constant push). `fail` names a `(scenario, severity, seed)` whose loop errors.
struct Toy {
    spec: Spec,
    noise: f64,
    fail: Option<(&'static str, f64, u64)>,
    /// The diagnosis each twin loop's twin came with.
    diagnoses: std::sync::Mutex<Vec<&'static str>>,
    /// Offer settings candidates for the paper policies ([`PAPER_GAINS`]).
    candidates: bool,
    /// Every adapting loop flown: `(scenario, seed, controller, candidate)`.
    flown: std::sync::Mutex<Vec<(String, u64, Adapt, usize)>>,
}

/// The toy's settings candidates of the paper policies: `(name, gain on fault runs, gain on
/// nominal runs)`. `paper`: candidate 1 tracks the faults best but harms the nominal runs
/// (gain 1.5: closed-loop pole −0.6 against the fixed MPC's 0.4), candidate 2 is harmless
/// (the fixed MPC's gain on nominal runs) and tracks the faults better than candidate 0.
/// `paper-any-alarm`: both harm the nominal runs, candidate 0 less.
const PAPER_GAINS: [(&str, f64, f64); 3] = [
    ("gain 0.6", 0.6, 0.6),
    ("fault gain 0.9, nominal 1.5", 0.9, 1.5),
    ("fault gain 0.7, nominal 0.5", 0.7, 0.5),
];
const ANY_ALARM_GAINS: [(&str, f64, f64); 2] = [
    ("fault gain 0.7, nominal 1.5", 0.7, 1.5),
    ("fault gain 0.9, nominal 1.8", 0.9, 1.8),
];

impl Toy {
    fn new(noise: f64, fail: Option<(&'static str, f64, u64)>) -> Self {
        Toy {
            spec: toy_spec(vec![
                Fault::new("bias", "abrupt", "environment_change"),
                Fault::new("gain", "gradual", "model_mismatch"),
            ]),
            noise,
            fail,
            diagnoses: std::sync::Mutex::new(Vec::new()),
            candidates: false,
            flown: std::sync::Mutex::new(Vec::new()),
        }
    }

    fn fly(&self, scenario: &str, severity: f64, seed: u64, k: f64) -> Recording {
        let onset = (scenario != "nominal").then_some(ONSET_S);
        let labels = Labels {
            scenario: scenario.into(),
            severity,
            fault_onset_s: onset,
            cause: None,
            seed: Some(seed),
        };
        let mut r = Recording::new(DT, 2, 1, 1, labels).unwrap();
        let mut rng = Rng(seed);
        let mut x = 0.0;
        for c in 0..CYCLES {
            let t = c as f64 * DT;
            let on = onset.is_some_and(|o| t >= o);
            let b = if scenario == "gain" && on {
                1.0 - 0.6 * severity * ((t - ONSET_S) / 20.0).min(1.0)
            } else {
                1.0
            };
            let push = if scenario == "bias" && on {
                0.3 * severity
            } else {
                0.0
            };
            let u = -k * x;
            let w = self.noise * rng.normal();
            let predicted = 0.9 * x + u;
            let next = 0.9 * x + b * u + push + w;
            r.push(&[x, next - predicted], &[u], x.abs(), &[w / self.noise])
                .unwrap();
            x = next;
        }
        r
    }
}

impl Plan for Toy {
    fn spec(&self) -> &Spec {
        &self.spec
    }

    fn record(&self, scenario: &str, severity: f64, seed: u64) -> Result<Recorded, String> {
        if self.fail == Some((scenario_static(scenario), severity, seed)) {
            return Err(format!("injected failure of {scenario} seed {seed}"));
        }
        let recording = self.fly(scenario, severity, seed, 0.5);
        let after: Vec<f64> = recording.error[(ONSET_S / DT) as usize..].to_vec();
        let rmse = (after.iter().map(|e| e * e).sum::<f64>() / after.len() as f64).sqrt();
        let max_error = recording.error.iter().copied().fold(0.0, f64::max);
        Ok(Recorded {
            recording,
            outcome: Outcome {
                diverged: false,
                rmse_after_fault: (scenario != "nominal").then_some(rmse),
                max_error,
                controller_us: 1.0,
            },
        })
    }

    fn adapt(
        &self,
        scenario: &str,
        seed: u64,
        how: Adapt,
        candidate: usize,
        twin: Option<Twin>,
    ) -> Result<AdaptOutcome, String> {
        assert_eq!(twin.is_some(), how.uses_twin());
        if let Some(t) = &twin {
            self.diagnoses.lock().unwrap().push(t.diagnosis_name());
        }
        self.flown
            .lock()
            .unwrap()
            .push((scenario.to_string(), seed, how, candidate));
        // the "adapting" controllers differ in gain only: enough to be compared
        let tuned = |gains: &[(&str, f64, f64)], default: f64| {
            if !self.candidates {
                return default;
            }
            let (_, on_fault, on_nominal) = gains[candidate];
            if scenario == "nominal" {
                on_nominal
            } else {
                on_fault
            }
        };
        let k = match how {
            Adapt::Fixed => 0.5,
            Adapt::Paper => tuned(&PAPER_GAINS, 0.6),
            Adapt::PaperAnyAlarm => tuned(&ANY_ALARM_GAINS, 0.7),
            Adapt::CauseRouted => 0.55,
            Adapt::CauseRoutedObserver => 0.52,
            Adapt::OffsetFree => 0.8,
        };
        let r = self.fly(scenario, 1.0, seed, k);
        // a nominal run is scored over the whole run
        let from = if scenario == "nominal" {
            0
        } else {
            (ONSET_S / DT) as usize
        };
        let after = &r.error[from..];
        Ok(AdaptOutcome {
            rmse_after_fault: Some(
                (after.iter().map(|e| e * e).sum::<f64>() / after.len() as f64).sqrt(),
            ),
            max_error: r.error.iter().copied().fold(0.0, f64::max),
            diverged: false,
            error: r.error.clone(),
            // the paper policy "changes the control period" once on odd seeds
            adaptations: if how == Adapt::Paper && seed % 2 == 1 {
                vec![("sampling_time_s".into(), 1)]
            } else {
                Vec::new()
            },
        })
    }

    fn candidates(&self, how: Adapt) -> Vec<String> {
        let names = |g: &[(&str, f64, f64)]| g.iter().map(|c| c.0.to_string()).collect();
        match how {
            Adapt::Paper if self.candidates => names(&PAPER_GAINS),
            Adapt::PaperAnyAlarm if self.candidates => names(&ANY_ALARM_GAINS),
            _ => Vec::new(),
        }
    }

    fn run_length_s(&self) -> Option<f64> {
        Some(CYCLES as f64 * DT)
    }
}

fn scenario_static(s: &str) -> &'static str {
    match s {
        "bias" => "bias",
        "gain" => "gain",
        _ => "nominal",
    }
}

/// The committed protocol with an entry for the toy plant (a 10 s deadline; 2 nominal runs
/// of 100 s per test seed).
fn protocol() -> Protocol {
    let mut p = Protocol::load(Path::new("docs/validation-protocol.json")).unwrap();
    p.plants.insert(
        "toy".into(),
        PlantProtocol {
            deadline_s: 10.0,
            nominal_test_runs_per_seed: 2,
            min_nominal_test_hours_per_seed: 0.05,
            adaptation_must_beat: vec!["gain".into()],
            sampling_time_adaptation: true,
        },
    );
    p
}

fn settings(far: f64) -> Settings {
    let mut st = Settings::new(protocol(), "toy", 1, 2, true).unwrap();
    st.far_per_hour = far;
    st.failure = FailurePolicy::new(0.2).unwrap();
    st
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("infotwin-study-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Shards `0..n` of the study into `dir`, read back from their files.
fn shards(plan: &Toy, st: &Settings, n: u64, dir: &Path) -> Vec<study::Part> {
    (0..n)
        .map(|i| {
            let part = study::run_shard(plan, st, Shard::new(i, n).unwrap(), dir, &()).unwrap();
            let path = study::write_part(dir, &part).unwrap();
            study::read_part(&path).unwrap()
        })
        .collect()
}

#[test]
fn two_shards_merged_equal_one_process_byte_for_byte() {
    // seed 2 of the gain fault at severity ½ fails: shard 1 holds it
    let plan = Toy::new(0.05, Some(("gain", 0.5, 2)));
    let st = settings(1.0);
    let one = tmp("one");
    let v1 = study::run(&plan, &st, &one, &()).unwrap();
    study::write_validation(&one, &v1, false).unwrap();

    let parts_dir = tmp("parts");
    let parts = shards(&plan, &st, 2, &parts_dir);
    // a part round-trips through its file unchanged
    assert_eq!(parts[0].shard(), Shard::new(0, 2).unwrap());
    assert_eq!(parts[0].fingerprint(), parts[1].fingerprint());
    // the failure is in shard 1 only
    assert_eq!(parts[0].failed_runs().count(), 0);
    assert_eq!(parts[1].failed_runs().count(), 1);
    let merged = tmp("merged");
    let dirs = vec![parts_dir.clone(), parts_dir.clone()];
    let v2 = study::merge(&parts, &dirs, &merged).unwrap();
    study::write_validation(&merged, &v2, false).unwrap();

    let a = std::fs::read(one.join("validation.json")).unwrap();
    let b = std::fs::read(merged.join("validation.json")).unwrap();
    assert!(a.len() > 1000);
    assert!(
        a == b,
        "merged validation.json differs from the one-process run"
    );
    // without timing, no wall-clock field is written
    let json: serde_json::Value = serde_json::from_slice(&a).unwrap();
    // the keys other tools read (issue 13)
    for role in ["train", "tune", "test", "nominal_test"] {
        assert_eq!(
            json["seed_roles"][role].as_array().map(Vec::len),
            Some(2),
            "{role}"
        );
    }
    assert_eq!(json["seed_roles"]["test"], serde_json::json!([1, 2]));
    assert_eq!(json["deadline_s"], serde_json::json!(10.0));
    assert!(json["nominal_test_hours"].as_f64().is_some_and(|h| h > 0.0));
    assert_eq!(json["adaptation"]["policy_chosen_on"], "tune");
    let verdicts = json["verdicts"].as_array().unwrap();
    // detection, two delays, two diagnoses, two of the chosen policy, and issue 14's six
    // (the toy plant asks for the eq. 11 check)
    assert_eq!(verdicts.len(), 13);
    // the paper policy changed Ts on seed 1 of each fault (the toy's rule), none diverged
    let ts = verdicts
        .iter()
        .find(|v| v["goal"].as_str().unwrap().contains("control period"))
        .unwrap();
    assert_eq!(ts["result"], "met", "{ts}");
    // the adaptation ratios: ratio of means over the paired seeds, against the per-controller
    // means of the scenario's details (computed separately)
    let ad = &json["adaptation"];
    assert_eq!(ad["nominal_seeds"], 2);
    // the fixed MPC's over each of the four twin policies
    assert_eq!(ad["nominal"].as_array().unwrap().len(), 4);
    // every twin loop's twin came with the learned diagnosis the study fitted on the tuning
    // runs (the cause-routed policies route on it)
    let seen = plan.diagnoses.lock().unwrap().clone();
    assert!(!seen.is_empty());
    assert!(seen.iter().all(|n| *n == "learned-signature"), "{seen:?}");
    for (f, sc) in ad["faults"]
        .as_array()
        .unwrap()
        .iter()
        .zip(json["scenarios"].as_array().unwrap())
    {
        assert_eq!(f["seeds"], 2);
        let mean = |k: &str| sc["rmse_after_fault"][k].as_f64().unwrap();
        for pair in f["vs_fixed"].as_array().unwrap() {
            let key = pair[0].as_str().unwrap();
            let got = pair[1]["value"].as_f64().unwrap();
            let want = mean(key) / mean("fixed");
            assert!((got - want).abs() < 1e-12, "{key}: {got} vs {want}");
        }
        // `[key, value]` pairs of the list `list`
        let keyed = |list: &str, key: &str| {
            let pairs = f[list].as_array().unwrap();
            pairs.iter().find(|p| p[0] == key).unwrap()[1].clone()
        };
        let want = mean("cause_routed") / mean("offset_free");
        let got = keyed("vs_offset_free", "cause_routed")["value"].as_f64();
        assert!((got.unwrap() - want).abs() < 1e-12);
        let paper_ts = keyed("sampling_time_runs", "paper_policy");
        assert_eq!(paper_ts, serde_json::json!([1, 0]));
    }
    for v in verdicts {
        assert!(v["goal"].is_string());
        let r = v["result"].as_str().unwrap();
        assert!(
            ["met", "not met", "not distinguishable"].contains(&r),
            "{r}"
        );
    }
    for sc in json["scenarios"].as_array().unwrap() {
        for rate in ["1", "0.1"] {
            let at = &sc["at_matched_far"][rate];
            for d in [
                "twin",
                "twin_info_only",
                "error_cusum",
                "innovation_cusum",
                "classical_union",
            ] {
                let x = &at[d];
                assert!(x.is_object() || x.is_null(), "{rate} {d}");
                if d != "twin_info_only" {
                    // the toy's one feature set is information-only: the twin is that too
                    for key in [
                        "detection_rate",
                        "detection_ci",
                        "median_delay_s",
                        "delay_ci",
                        "censored_mean_delay_s",
                    ] {
                        assert!(x.is_null() || x.get(key).is_some(), "{rate} {d} {key}");
                    }
                }
            }
        }
    }
    for key in ["wall_s", "twin_us_per_cycle", "mpc_us_per_cycle"] {
        assert!(json.get(key).is_none(), "{key}");
    }
    // with timing they are
    study::write_validation(&one, &v1, true).unwrap();
    let timed: serde_json::Value =
        serde_json::from_slice(&std::fs::read(one.join("validation.json")).unwrap()).unwrap();
    assert!(timed["wall_s"].as_f64().is_some_and(|w| w > 0.0));
    // the failed seed is carried into the merged list, with the label and index of the
    // one-process run; the study still scored the other runs
    assert_eq!(v2.failed_recorded.failed, 1);
    assert_eq!(v2.failed_recorded.failures, v1.failed_recorded.failures);
    let f = &v2.failed_recorded.failures[0];
    assert_eq!(f.seed, Some(2));
    assert_eq!(f.label, "record gain severity 0.5");
    assert!(f.error.contains("injected failure"));
    assert_eq!(v2.failed_recorded.items, v1.failed_recorded.items);
    assert_eq!(v2.loops, v1.loops);
    // the figures: two summaries and the two run figures, copied from the shard holding them
    // (and a delay-vs-false-alarms figure per fault)
    assert_eq!(v2.figures.len(), 6, "{:?}", v2.figures);
    for f in &v2.figures {
        let a = std::fs::read(one.join(f)).unwrap();
        let b = std::fs::read(merged.join(f)).unwrap();
        assert!(a == b, "{f} differs");
    }
    // the document: a plant section with the protocol, the verdicts side by side and one
    // block per seed range; rewriting one range keeps the other
    let doc = one.join("VALIDATION.md");
    std::fs::write(
        &doc,
        "# old\n\n<!-- BEGIN toy -->\nold layout\n<!-- END toy -->\n",
    )
    .unwrap();
    let md = study::markdown(&v1, "cmd one");
    study::write_doc_study(&doc, &v1, &md).unwrap();
    let mut v3 = v1.clone();
    v3.seed_roles.test = [1001, 1002];
    v3.verdicts[0].result = "changed".into();
    study::write_doc_study(&doc, &v3, &study::markdown(&v3, "cmd three")).unwrap();
    study::write_doc_study(&doc, &v1, &md).unwrap();
    let text = std::fs::read_to_string(&doc).unwrap();
    assert!(!text.contains("old layout"));
    assert_eq!(text.matches("<!-- BEGIN toy study 1 -->").count(), 1);
    assert_eq!(text.matches("<!-- BEGIN toy study 1001 -->").count(), 1);
    assert!(text.find("study 1 -->").unwrap() < text.find("study 1001 -->").unwrap());
    assert!(
        text.contains("\"matched_rates_per_hour\""),
        "the protocol is quoted"
    );
    assert!(
        text.contains("| goal | seeds 1–2 | seeds 1001–1002 |"),
        "{text}"
    );
    let first = &v1.verdicts[0];
    assert!(
        text.contains(&format!(
            "| {} | **{}** | **changed** |",
            first.goal, first.result
        )),
        "{text}"
    );
    assert!(text.contains("cmd one") && text.contains("cmd three"));
    // each range links its own figures
    assert!(text.contains("](figures/toy-seeds-1/toy-sensitivity.svg)"));
    assert!(text.contains("](figures/toy-seeds-1001/toy-sensitivity.svg)"));
    for d in [one, parts_dir, merged] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn parts_that_are_not_one_study_are_refused() {
    let plan = Toy::new(0.05, None);
    let dir = tmp("refused");
    let parts = shards(&plan, &settings(1.0), 2, &dir);
    let out = dir.join("out");
    let dirs = |n: usize| vec![dir.clone(); n];
    let merge = |p: &[study::Part]| match study::merge(p, &dirs(p.len()), &out) {
        Err(StudyError::Merge(e)) => e,
        other => panic!("{other:?}"),
    };
    assert_eq!(merge(&[]), MergeError::NoParts);
    assert_eq!(
        merge(&parts[..1]),
        MergeError::Missing { index: 1, count: 2 }
    );
    assert_eq!(
        merge(&[parts[0].clone(), parts[0].clone()]),
        MergeError::Duplicate { index: 0 }
    );
    // other settings (the false-alarm target)
    let other =
        study::run_shard(&plan, &settings(2.0), Shard::new(1, 2).unwrap(), &dir, &()).unwrap();
    assert_eq!(
        merge(&[parts[0].clone(), other]),
        MergeError::Settings { index: 1 }
    );
    // same settings, other training runs (a noisier plant): other frozen choices
    let noisy = Toy::new(0.08, None);
    let other =
        study::run_shard(&noisy, &settings(1.0), Shard::new(1, 2).unwrap(), &dir, &()).unwrap();
    assert!(matches!(
        merge(&[parts[0].clone(), other]),
        MergeError::Fingerprint { index: 1, .. }
    ));
    // a part of a study in three shards
    let third =
        study::run_shard(&plan, &settings(1.0), Shard::new(2, 3).unwrap(), &dir, &()).unwrap();
    assert!(matches!(
        merge(&[parts[0].clone(), third]),
        MergeError::ShardCount {
            index: 2,
            expected: 2,
            got: 3
        }
    ));
    // an edited part no longer matches its fingerprint
    let mut json = serde_json::to_value(&parts[1]).unwrap();
    json["frozen"]["tube"] = serde_json::json!(5.0);
    let edited: study::Part = serde_json::from_value(json).unwrap();
    assert_eq!(
        merge(&[parts[0].clone(), edited]),
        MergeError::Corrupt { index: 1 }
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Roles from ranges in order (learning … nominal test), checked.
fn roles(edges: u64, r: [std::ops::Range<u64>; 7]) -> Result<SeedRoles, SeedError> {
    let [learn, calibrate, verify, tune, nominal_tune, test, nominal_test] = r;
    let roles = SeedRoles {
        train: TrainSeeds {
            edges,
            learn,
            calibrate,
            verify,
        },
        tune,
        nominal_tune,
        test,
        nominal_test,
    };
    roles.check().map(|()| roles)
}

#[test]
fn overlapping_seed_roles_are_refused() {
    let valid = [1..3, 3..5, 5..9, 100..102, 102..110, 200..202, 300..308];
    assert!(roles(0, valid.clone()).is_ok());
    // verification runs that are also calibration runs
    let mut r = valid.clone();
    r[1] = 3..6;
    assert_eq!(
        roles(0, r).unwrap_err(),
        SeedError::Overlap {
            a: "calibration",
            a_range: 3..6,
            b: "verification",
            b_range: 5..9,
            seed: 5
        }
    );
    // one role of the valid roles above changed (`None`: the edge seed), and the overlap it
    // makes: a tuning seed that is a test seed, nominal test seeds running into the training
    // seeds, the edge run a training seed of its own, fault and nominal tuning sharing seeds,
    // and nominal test runs sharing seeds (noise) with the fault test runs
    for (edges, change, overlap) in [
        (0, Some((5, 101..103)), ("fault tuning", "fault test", 101)),
        (0, Some((6, 8..30)), ("verification", "nominal test", 8)),
        (2, None, ("edge", "learning", 2)),
        (
            0,
            Some((4, 100..110)),
            ("fault tuning", "nominal tuning", 100),
        ),
        (0, Some((6, 200..208)), ("fault test", "nominal test", 200)),
    ] {
        let mut r = valid.clone();
        if let Some((i, range)) = change {
            r[i] = range;
        }
        let got = roles(edges, r);
        assert!(
            matches!(got, Err(SeedError::Overlap { a, b, seed, .. }) if (a, b, seed) == overlap),
            "{got:?}"
        );
    }
    let mut r = valid.clone();
    r[0] = 1..1;
    assert!(matches!(
        roles(0, r),
        Err(SeedError::Empty { role: "learning" })
    ));
    // the protocol's roles: test seeds running into the training seeds are refused with an
    // error naming both ranges; none, or overflowing
    let p = protocol();
    let seeds = &p.seeds;
    let e = SeedRoles::from_protocol(seeds, 4, 49_990, 50, false).unwrap_err();
    assert!(matches!(e, SeedError::Overlap { .. }), "{e:?}");
    let text = e.to_string();
    assert!(
        text.contains("49990..50040") && text.contains("50000..50001"),
        "{text}"
    );
    assert_eq!(
        SeedRoles::from_protocol(seeds, 4, 1, 0, false),
        Err(SeedError::NoTestSeeds)
    );
    assert!(matches!(
        SeedRoles::from_protocol(seeds, 4, u64::MAX - 3, 1, false),
        Err(SeedError::Overflow { .. })
    ));
    // the study's nominal test seeds are disjoint from its fault seeds and from the
    // replication's (seed-start 1001)
    let a = SeedRoles::from_protocol(seeds, 60, 1, 50, false).unwrap();
    let b = SeedRoles::from_protocol(seeds, 60, 1001, 50, false).unwrap();
    assert_eq!(a.spans().nominal_test, [1_000_060, 1_003_059]);
    assert!(a.nominal_test.end <= b.nominal_test.start);
    assert!(!a.nominal_test.contains(&b.test.start));
    // shards
    assert!("0/0".parse::<Shard>().is_err());
    assert!("a/2".parse::<Shard>().is_err());
    assert_eq!("1/2".parse::<Shard>().unwrap().to_string(), "1/2");
    let s = Shard::new(1, 3).unwrap();
    let owned: Vec<u64> = (10..20).filter(|&x| s.owns(&(10..20), x)).collect();
    assert_eq!(owned, [11, 14, 17]);
}

/// The study does not run for a plant the protocol has no entry for, nor with nominal test
/// runs shorter than the protocol's hours per test seed.
#[test]
fn the_protocol_is_required() {
    let plan = Toy::new(0.05, None);
    let dir = tmp("protocol");
    let mut st = settings(1.0);
    st.protocol.plants.remove("toy");
    let e = study::run_shard(&plan, &st, Shard::ALL, &dir, &()).unwrap_err();
    assert!(matches!(e, StudyError::Protocol(_)), "{e}");
    assert!(e.to_string().contains("toy"), "{e}");
    // 2 runs of 100 s per test seed, 1 h asked for: refused before anything runs
    let mut st = settings(1.0);
    st.quick = false;
    if let Some(t) = st.protocol.plants.get_mut("toy") {
        t.min_nominal_test_hours_per_seed = 1.0;
    }
    let e = study::run_shard(&plan, &st, Shard::ALL, &dir, &()).unwrap_err();
    assert!(matches!(e, StudyError::NominalHours { runs: 2, .. }), "{e}");
    // the settings refuse a plant without an entry
    assert!(matches!(
        Settings::new(protocol(), "boat", 1, 2, true),
        Err(StudyError::Protocol(_))
    ));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// With an innovation feature set first, the information-only twin is chosen among the
/// other sets (optimizer inputs and actions only), and compared at the matched rates.
#[test]
fn the_information_only_twin_uses_no_innovation_feature() {
    let mut plan = Toy::new(0.05, None);
    plan.spec.features = vec![
        Features::new("error+residual", &[("x", 0, 0), ("r", 1, 0)]).with_innovations(),
        Features::new("error", &[("x", 0, 0)]),
    ];
    let dir = tmp("info-only");
    let v = study::run(&plan, &settings(1.0), &dir, &()).unwrap();
    // the full twin chooses among both sets (here the tuning runs pick either), the
    // information-only one among the innovation-free set alone
    assert!(v
        .configs
        .iter()
        .any(|c| c.config.features == "error+residual"));
    assert!(v.configs.iter().any(|c| c.config.features == "error"));
    assert_eq!(
        v.info_config.as_ref().map(|c| c.features.as_str()),
        Some("error")
    );
    // both twins have an operating curve over every scale of the protocol
    let n = v.threshold_scales.len();
    assert_eq!(v.far_by_scale.twin.len(), n);
    assert_eq!(v.far_by_scale.twin_info_only.len(), n);
    for s in &v.scenarios {
        assert_eq!(s.operating_characteristics.twin_info_only.len(), n);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// RMSE of the toy's nominal run on `seed` under gain `k`, over the whole run.
fn nominal_rmse(plan: &Toy, seed: u64, k: f64) -> f64 {
    let r = plan.fly("nominal", 0.0, seed, k);
    (r.error.iter().map(|e| e * e).sum::<f64>() / r.error.len() as f64).sqrt()
}

#[test]
fn settings_candidates_are_chosen_on_the_tuning_seeds_under_the_no_harm_bound() {
    let mut plan = Toy::new(0.05, None);
    plan.candidates = true;
    let st = settings(1.0);
    let dir = tmp("candidates");
    let v = study::run(&plan, &st, &dir, &()).unwrap();
    let c = &v.adaptation.candidates;
    assert_eq!(c.len(), 2, "{c:?}");
    let (paper, any) = (&c[0], &c[1]);
    assert_eq!(paper.policy, "paper");
    assert_eq!(any.policy, "paper-any-alarm");
    assert_eq!(paper.candidates.len(), 3);
    // the nominal ratios, recomputed here from the toy's own runs on the nominal tuning seeds
    let seeds = st.seeds.nominal_tune.clone();
    let fixed: f64 = seeds.clone().map(|s| nominal_rmse(&plan, s, 0.5)).sum();
    for (got, (_, _, k)) in paper.candidates.iter().zip(PAPER_GAINS) {
        let want = seeds
            .clone()
            .map(|s| nominal_rmse(&plan, s, k))
            .sum::<f64>()
            / fixed;
        let ratio = got.nominal_ratio.unwrap();
        assert!(
            (ratio - want).abs() < 1e-12,
            "{}: {ratio} vs {want}",
            got.name
        );
    }
    let bound = 1.0 + st.protocol.goals.adaptation.nominal_rmse_increase_at_most;
    let fault = |i: usize| paper.candidates[i].fault_ratio.unwrap();
    let nominal = |i: usize| paper.candidates[i].nominal_ratio.unwrap();
    // the best on the faults harms the nominal runs, so the better harmless one is chosen
    assert!(fault(1) < fault(2) && fault(2) < fault(0), "{paper:?}");
    assert!(nominal(1) > bound && nominal(0) <= bound && nominal(2) <= bound);
    assert_eq!(paper.chosen, PAPER_GAINS[2].0);
    // none harmless: the least harmful, though it tracks the faults worse
    let (f0, f1) = (
        any.candidates[0].fault_ratio.unwrap(),
        any.candidates[1].fault_ratio.unwrap(),
    );
    assert!(f1 < f0);
    assert!(any
        .candidates
        .iter()
        .all(|c| c.nominal_ratio.unwrap() > bound));
    assert_eq!(any.chosen, ANY_ALARM_GAINS[0].0);
    // the policy's tuning ratio is its chosen candidate's
    let tune = |p: &str| {
        v.adaptation
            .tune_ratios
            .iter()
            .find(|r| r.0 == p)
            .unwrap()
            .1
    };
    assert_eq!(tune("paper"), Some(fault(2)));
    assert_eq!(tune("paper-any-alarm"), Some(f0));
    // the test seeds (1 and 2) flew the chosen candidates only; the tuning seeds every one
    let flown = plan.flown.lock().unwrap();
    let used = |how: Adapt, test: bool| {
        let mut c: Vec<usize> = flown
            .iter()
            .filter(|f| f.2 == how && (f.1 <= 2) == test)
            .map(|f| f.3)
            .collect();
        c.sort_unstable();
        c.dedup();
        c
    };
    assert_eq!(used(Adapt::Paper, true), vec![2]);
    assert_eq!(used(Adapt::PaperAnyAlarm, true), vec![0]);
    assert_eq!(used(Adapt::Paper, false), vec![0, 1, 2]);
    assert_eq!(used(Adapt::CauseRouted, false), vec![0]);
    // nominal tuning loops: the fixed MPC and every candidate of the two policies, per seed
    let nominal_tuning = flown
        .iter()
        .filter(|f| f.0 == "nominal" && st.seeds.nominal_tune.contains(&f.1))
        .count();
    assert_eq!(nominal_tuning, seeds.count() * (1 + 3 + 2));
    // the report names the choice
    let md = study::markdown(&v, "toy");
    assert!(
        md.contains("Settings candidates, chosen on the tuning seeds"),
        "{md}"
    );
    assert!(md.contains("chose fault gain 0.7, nominal 0.5"));
}
