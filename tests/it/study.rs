//! The study runner: plan, statistics, a small study end to end.

use holospray_app::study::*;

#[test]
fn the_square_counterbalances_the_order() {
    let specs = plan(6, 1, &MODES);
    assert_eq!(specs.len(), 54);
    for mode in MODES {
        for order in 1..=3 {
            let n =
                specs.iter().filter(|s| s.mode == mode && s.order == order && s.round == 1).count();
            assert_eq!(n, 2, "{mode} at place {order}");
        }
    }
    assert_eq!(mode_order(1, &MODES), ["semi_auto", "auto", "manual"]);
    let seeds: std::collections::BTreeSet<u64> = specs.iter().map(|s| s.seed).collect();
    assert_eq!(seeds.len(), 54, "every trial its own seed");
}

#[test]
fn stats_of_a_hand_computed_case() {
    let s = stats(&[1.0, 2.0, 3.0, 10.0]);
    assert_eq!((s.n, s.median, s.mean), (4, 2.5, 4.0));
    // sd = sqrt(((9 + 4 + 1 + 36) / 3)) = sqrt(50/3); sem = sd / 2
    assert!((s.sem - (50.0f64 / 3.0).sqrt() / 2.0).abs() < 1e-12);
    // One value: its median and mean, no SEM; none: nothing.
    let one = stats(&[7.0]);
    assert_eq!((one.n, one.median, one.mean), (1, 7.0, 7.0));
    assert!(one.sem.is_nan());
    let none = stats(&[f64::NAN]);
    assert!(none.n == 0 && none.median.is_nan() && none.mean.is_nan());
}

#[test]
fn a_small_study_runs_and_the_same_seed_gives_the_same_trials_csv() {
    // A light study (coarser atlas, a tenth of the particles, 10 s trials): this checks the
    // protocol and its determinism, not the outcomes.
    let mut c = holospray::config::Config::default();
    c.sim.max_duration_s = 10.0;
    c.mannequin.atlas_size = 64;
    c.nozzle.particle_rate_hz = 2000.0;
    let none = Default::default();
    let a = run_study(&c, 3, 5, 2, None, None, |_, _| {}).unwrap();
    assert_eq!(a.len(), 27);
    let b = run_study(&c, 3, 5, 1, None, None, |_, _| {}).unwrap();
    assert_eq!(
        trials_csv(&a, &none),
        trials_csv(&b, &none),
        "same seed, other thread count, same file"
    );
    let csv = trials_csv(&a, &none);
    let header = csv.lines().next().unwrap();
    for col in [
        "participant",
        "mode",
        "pattern",
        "round",
        "order",
        "mse_bbox",
        "time_10_90_final_score_s",
        "time_10_90_max_score_s",
        "time_10_90_final_coverage_s",
        "final_score",
        "coverage",
        "volume_emitted_ml",
        "duration_s",
    ] {
        assert!(header.split(',').any(|h| h == col), "trials.csv lacks {col}");
    }
    // Every row has the header's columns (the TLX ones empty without a form).
    let n = header.split(',').count();
    assert_eq!(n, 43);
    assert!(csv.lines().all(|l| l.split(',').count() == n));
    // The TLX empty without a form; a simulated study's trials are scored, run once, with
    // no note and no session's calibration.
    assert!(csv.lines().nth(1).unwrap().ends_with(",,,,,,,,,,,,,,,false,false,,"));
    // Each participant: 9 trials, each mode once per pattern.
    for p in 0..3 {
        let mine: Vec<_> = a.iter().filter(|r| r.spec.participant == p).collect();
        assert_eq!(mine.len(), 9);
        for mode in MODES {
            assert_eq!(mine.iter().filter(|r| r.spec.mode == mode).count(), 3);
        }
        // The same person: the same traits in every trial.
        assert!(mine.windows(2).all(|w| w[0].traits == w[1].traits));
    }
    assert!(summary_csv(&a).lines().count() > 1 + 3 * 4 * 5);
    assert!(!summary_csv(&a).contains("NaN"), "undefined values are empty cells");
    assert!(
        figure(&a, holospray::components::Metric::MseBbox, "MSE", "MSE")
            .unwrap()
            .starts_with(b"\x89PNG")
    );
    let other = run_study(&c, 3, 6, 2, None, None, |_, _| {}).unwrap();
    assert_ne!(trials_csv(&other, &none), csv);
    // The state of a study of which every other trial finished, through its JSON, resumed:
    // the same rows as the whole run, only the missing ones run again.
    let partial: Vec<Option<TrialRow>> =
        a.iter().enumerate().map(|(i, r)| (i % 2 == 0).then(|| r.clone())).collect();
    let state = StudyState::of(3, 5, false, &c, &partial);
    let json = serde_json::to_string(&state).unwrap();
    let back: StudyState = serde_json::from_str(&json).unwrap();
    assert_eq!(back.trials.iter().filter(|t| t.is_none()).count(), 13);
    let mut ran = 0;
    let resumed =
        resume_study(&back.config, 3, 5, 2, None, None, back.rows(), None, |d, _| ran = d)
            .unwrap()
            .into_iter()
            .map(|r| r.expect("every trial finished"))
            .collect::<Vec<_>>();
    assert_eq!(ran, 27);
    assert_eq!(trials_csv(&resumed, &none), csv, "resumed equals the whole run");
    assert_eq!(summary_csv(&resumed), summary_csv(&a));
    // Shard 2 of 3 runs participant 2's nine trials only, the same as in the whole run.
    let share = Some(Shard { k: 2, n: 3 });
    let mut ran = 0;
    let shard_rows =
        resume_study(&c, 3, 5, 2, None, None, vec![None; 27], share, |d, _| ran = d).unwrap();
    assert_eq!(ran, 9);
    let mine: Vec<TrialRow> = shard_rows.iter().flatten().cloned().collect();
    assert!(mine.iter().all(|r| r.spec.participant == 1), "only participant 2 ran");
    let whole: Vec<TrialRow> = a.iter().filter(|r| r.spec.participant == 1).cloned().collect();
    assert_eq!(trials_csv(&mine, &none), trials_csv(&whole, &none));
    // The three shards' states merge into the whole study's; a shard missing, given twice,
    // of another study or unfinished is refused.
    let shard = |k: u32, of: &[TrialRow]| holospray_app::shard::ShardDir {
        dir: format!("shard{k}").into(),
        state: StudyState {
            shard: Some(Shard { k, n: 3 }),
            ..StudyState::of(
                3,
                5,
                false,
                &c,
                &of.iter()
                    .map(|r| Shard { k, n: 3 }.owns(r.spec.participant).then(|| r.clone()))
                    .collect::<Vec<_>>(),
            )
        },
    };
    let dirs: Vec<_> = [3, 1, 2].iter().map(|&k| shard(k, &a)).collect();
    let merged = holospray_app::shard::merge(&dirs).unwrap();
    let whole = StudyState::of(3, 5, false, &c, &a.iter().cloned().map(Some).collect::<Vec<_>>());
    assert_eq!(serde_json::to_string(&merged).unwrap(), serde_json::to_string(&whole).unwrap());
    let err = |d: Vec<holospray_app::shard::ShardDir>| holospray_app::shard::merge(&d).unwrap_err();
    assert!(err(vec![shard(1, &a), shard(2, &a)]).contains("shard 3/3 missing"));
    assert!(err(vec![shard(1, &a), shard(1, &a), shard(2, &a)]).contains("both shard 1/3"));
    let mut other = shard(3, &a);
    other.state.seed = 6;
    assert!(err(vec![shard(1, &a), shard(2, &a), other]).contains("not shards of one study"));
    let mut no_shard = shard(3, &a);
    no_shard.state.shard = Some(Shard { k: 4, n: 3 });
    assert!(err(vec![shard(1, &a), shard(2, &a), no_shard]).contains("which is no shard"));
    let mut unfinished = shard(2, &a);
    let i = unfinished.state.trials.iter().position(Option::is_some).unwrap();
    unfinished.state.trials[i] = None;
    assert!(
        err(vec![shard(1, &a), unfinished, shard(3, &a)]).contains("1 of its trials unfinished")
    );
    // An interrupted row is marked and left out of the summary.
    let mut cut = a.clone();
    cut[0].interrupted = true;
    assert!(trials_csv(&cut, &none).lines().nth(1).unwrap().contains(",interrupted,"));
    assert_ne!(summary_csv(&cut), summary_csv(&a));
}

#[test]
fn a_merge_takes_each_shard_once_and_wants_them_all() {
    // What `study merge` and `modes merge` check of the shards given, K/N as a state file says.
    use holospray_app::shard::Cover;
    use std::path::Path;
    let (a, b) = (Path::new("a"), Path::new("b"));
    let mut cover = Cover::new(2, "bench.json", "holospray modes");
    assert!(cover.add(a, Shard { k: 0, n: 2 }).unwrap_err().contains("which is no shard"));
    assert!(cover.add(a, Shard { k: 3, n: 2 }).unwrap_err().contains("which is no shard"));
    cover.add(a, Shard { k: 1, n: 2 }).unwrap();
    assert!(cover.add(b, Shard { k: 1, n: 2 }).unwrap_err().contains("both shard 1/2"));
    assert!(cover.finish().unwrap_err().contains("shard 2/2 missing"));
}
