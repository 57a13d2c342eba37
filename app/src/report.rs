//! `DIR/analysis/report.html` and its figures: the seed's figs. 5a, 5b, 6, 7 and 8 made from a
//! study folder's `trials.csv` (and, for fig. 8, its recordings), the statistics of
//! [`crate::analysis`], the rows and participants left out and why, and the command and version
//! that made it. The page is one file: its figures are in it as PNG data, and written beside it.

use crate::analysis::{
    Comparison, METRICS, Skipped, StudyStats, Trial, in_order, participant_means,
};
use holospray::components::Metric;
use holospray::domain::figure::{BoxChart, Boxes, PALETTE, grid};
use holospray::domain::metrics::TimeBasis;
use holospray::domain::tlx::Subscale;
use std::fmt::Write as _;
use std::path::Path;

/// What the report is made from.
pub struct Input<'a> {
    pub dir: &'a Path,
    pub trials: &'a [Trial],
    pub skipped: &'a Skipped,
    pub stats: &'a StudyStats,
    pub modes: &'a [String],
    pub basis: TimeBasis,
    /// The command line that made it.
    pub command: String,
    /// What the console said of the data (too few participants, one mode, …).
    pub notes: &'a [String],
}

/// One figure of the report.
pub struct Figure {
    /// Its file in `analysis/`.
    pub file: String,
    pub title: String,
    pub caption: String,
    pub png: Vec<u8>,
}

/// The patterns of `trials`, in the study's round order, then any other by name.
fn patterns(trials: &[Trial]) -> Vec<String> {
    in_order(trials.iter().map(|t| &t.pattern), &holospray::domain::mask::BUILTIN_PATTERNS)
}

/// The `trials.csv` column of the 10→90 % time on `basis`.
fn time_column(basis: TimeBasis) -> &'static str {
    Metric::time_10_90(basis).column()
}

/// Box plots of `metric` per trial, by pattern (round) and mode.
fn by_round(
    input: &Input<'_>,
    metric: &str,
    title: &str,
    y_label: &str,
    size: (u32, u32),
) -> Result<Vec<u8>, String> {
    let pats = patterns(input.trials);
    BoxChart {
        title: title.into(),
        y_label: y_label.into(),
        groups: pats.iter().enumerate().map(|(i, p)| format!("round {} ({p})", i + 1)).collect(),
        series: input
            .modes
            .iter()
            .enumerate()
            .map(|(i, mode)| Boxes {
                name: mode.clone(),
                colour: PALETTE[i % PALETTE.len()],
                values: pats
                    .iter()
                    .map(|p| {
                        input
                            .trials
                            .iter()
                            .filter(|t| t.mode == *mode && t.pattern == *p)
                            .filter_map(|t| t.values[metric])
                            .collect()
                    })
                    .collect(),
            })
            .collect(),
        y_range: None,
        width: size.0,
        height: size.1,
    }
    .render()
    .map(|img| img.to_png())
    .map_err(String::from)
}

/// Per mode, the participants' values of `value` (the mean of each one's trials of the mode).
fn per_participant(input: &Input<'_>, value: impl Fn(&Trial) -> Option<f64>) -> Vec<Vec<f64>> {
    let all: Vec<&Trial> = input.trials.iter().collect();
    let means = participant_means(&all, input.modes, value);
    (0..input.modes.len()).map(|m| means.iter().filter_map(|(_, v)| v[m]).collect()).collect()
}

/// The figures, in the report's order; what could not be drawn, and why, as notes.
pub fn figures(input: &Input<'_>) -> Result<(Vec<Figure>, Vec<String>), String> {
    let mut out = Vec::new();
    let mut missing = Vec::new();
    let has_tlx = input.trials.iter().any(|t| t.values["tlx_weighted"].is_some());
    if has_tlx {
        let values = per_participant(input, |t| t.values["tlx_weighted"]);
        let png = BoxChart {
            title: "NASA-TLX weighted score by mode".into(),
            y_label: "weighted workload (0 to 100)".into(),
            groups: vec!["all patterns (one form per participant and mode)".into()],
            series: input
                .modes
                .iter()
                .zip(values)
                .enumerate()
                .map(|(i, (m, v))| Boxes {
                    name: m.clone(),
                    colour: PALETTE[i % PALETTE.len()],
                    values: vec![v],
                })
                .collect(),
            y_range: Some((0.0, 100.0)),
            width: 700,
            height: 460,
        }
        .render()?
        .to_png();
        out.push(Figure {
            file: "fig5a_tlx_weighted.png".into(),
            title: "Fig. 5a: task load by mode".into(),
            caption: "The NASA-TLX weighted score (0 to 100, higher is more load), one point per \
                      participant and mode."
                .into(),
            png,
        });
        let weights: Vec<Vec<Vec<f64>>> = (0..Subscale::ALL.len())
            .map(|k| per_participant(input, |t| t.tlx_weights[k]))
            .collect();
        let png = BoxChart {
            title: "NASA-TLX weights by subscale and mode".into(),
            y_label: "weight (comparisons won, 0 to 5)".into(),
            groups: Subscale::ALL.iter().map(|s| s.key().replace('_', " ")).collect(),
            series: input
                .modes
                .iter()
                .enumerate()
                .map(|(i, m)| Boxes {
                    name: m.clone(),
                    colour: PALETTE[i % PALETTE.len()],
                    values: weights.iter().map(|per_mode| per_mode[i].clone()).collect(),
                })
                .collect(),
            y_range: Some((0.0, 5.0)),
            width: 1000,
            height: 480,
        }
        .render()?
        .to_png();
        out.push(Figure {
            file: "fig5b_tlx_weights.png".into(),
            title: "Fig. 5b: what the load was made of".into(),
            caption: "The weight of each NASA-TLX subscale (how many of its 5 pairwise \
                      comparisons it won), per participant and mode."
                .into(),
            png,
        });
    } else {
        missing.push(
            "Figs. 5a and 5b (NASA-TLX): no form in trials.csv (a simulated participant fills \
             in none; the mirror's study mode records them)."
                .to_string(),
        );
    }
    for basis in
        std::iter::once(input.basis).chain(TimeBasis::ALL.into_iter().filter(|b| *b != input.basis))
    {
        let chosen = basis == input.basis;
        let size = if chosen { (900, 520) } else { (620, 420) };
        let png = by_round(
            input,
            time_column(basis),
            &format!("Time from {}", basis.describe()),
            "time (s)",
            size,
        )?;
        out.push(Figure {
            file: format!("fig6_time_10_90_{}.png", basis.name().replace('-', "_")),
            title: if chosen {
                format!("Fig. 6: the 10 to 90 % time ({}, the basis chosen)", basis.name())
            } else {
                format!("Fig. 6 on another basis: {}", basis.name())
            },
            caption: format!(
                "Time from {} per trial, by round and mode; a trial on which it is undefined \
                 is left out ({} of {} here).",
                basis.describe(),
                input.trials.iter().filter(|t| t.values[time_column(basis)].is_none()).count(),
                input.trials.len()
            ),
            png,
        });
    }
    out.push(Figure {
        file: "fig7_mse_bbox.png".into(),
        title: "Fig. 7: MSE in the target box".into(),
        caption: "The mean of ((d − t)/T)² over the texels in the target's bounding box, per \
                  trial, by round and mode (0 is perfect)."
            .into(),
        png: by_round(
            input,
            "mse_bbox",
            "MSE in the target's bounding box",
            "MSE (no unit)",
            (900, 520),
        )?,
    });
    match typical(input) {
        Ok((png, caption)) => out.push(Figure {
            file: "fig8_typical.png".into(),
            title: "Fig. 8: a typical result per mode and pattern".into(),
            caption,
            png,
        }),
        Err(why) => missing.push(format!("Fig. 8 (typical dose maps): {why}")),
    }
    Ok((out, missing))
}

/// Fig. 8: per mode (rows) and pattern (columns), the final dose map of the trial whose MSE is
/// nearest the condition's median (the first such in the table), from its recording.
fn typical(input: &Input<'_>) -> Result<(Vec<u8>, String), String> {
    let dir = input.dir.join("trials");
    if !dir.is_dir() {
        return Err(format!(
            "no recordings ({} is absent: the study ran with --no-record)",
            dir.display()
        ));
    }
    let pats = patterns(input.trials);
    let mut tiles = Vec::new();
    let mut picked = Vec::new();
    let mut scenes: Vec<(String, crate::Scene)> = Vec::new();
    for mode in input.modes {
        for p in &pats {
            let of: Vec<&Trial> = input
                .trials
                .iter()
                .filter(|t| t.mode == *mode && t.pattern == *p && t.values["mse_bbox"].is_some())
                .collect();
            let mses: Vec<f64> = of.iter().filter_map(|t| t.values["mse_bbox"]).collect();
            if mses.is_empty() {
                return Err(format!("no trial of {mode} on {p} has an MSE"));
            }
            let median = holospray::domain::stats::median(&mses);
            let best = of
                .iter()
                .min_by(|a, b| {
                    let d = |t: &Trial| (t.values["mse_bbox"].unwrap_or(f64::NAN) - median).abs();
                    d(a).total_cmp(&d(b))
                })
                .expect("one trial at least");
            let first = best.recording_name().ok_or("a participant that is not a number")?;
            // A trial run again in a session with people is recorded as `…-run2`, `…-run3`:
            // the row scored is the last run's.
            let stem = first.trim_end_matches(".mcap");
            let name = (2..)
                .map(|k| format!("{stem}-run{k}.mcap"))
                .take_while(|n| dir.join(n).is_file())
                .last()
                .unwrap_or(first.clone());
            let path = dir.join(&name);
            let rec = holospray_record::reader::Recording::open(&path)
                .map_err(|e| format!("{}: {e}", path.display()))?;
            let (w, h, doses) = rec
                .final_doses()
                .ok_or_else(|| format!("{} has no dose snapshot", path.display()))?
                .map_err(|e| format!("{}: {e}", path.display()))?;
            let key = serde_json::to_string(&rec.run.config).unwrap_or_default();
            if !scenes.iter().any(|(k, _)| *k == key) {
                let scene = crate::load_scene(&rec.run.config)
                    .map_err(|e| format!("{}: its mannequin or target: {e}", path.display()))?;
                scenes.push((key.clone(), scene));
            }
            let scene = &scenes.iter().find(|(k, _)| *k == key).expect("just added").1;
            let atlas = &scene.surface.atlas;
            if (atlas.width, atlas.height, atlas.texels.len()) != (w, h, doses.len()) {
                return Err(format!(
                    "{}: its doses ({w} × {h}, {} texels) do not fit its mannequin's atlas",
                    path.display(),
                    doses.len()
                ));
            }
            let scale = (280 / atlas.width.max(1)).max(1);
            let labels = holospray::domain::dose_image::DoseLabels {
                title: vec![
                    format!("{mode}, {p}"),
                    format!(
                        "participant {}, MSE {:.3}",
                        best.participant,
                        best.values["mse_bbox"].unwrap_or(f64::NAN)
                    ),
                ],
                t_ml_per_m2: rec.run.config.target.dose_ml_per_m2,
                part_of: None,
                parts: &[],
                note: None,
                legend: false,
            };
            tiles.push(holospray::domain::dose_image::render_dose_map(
                atlas,
                &scene.pattern.is_target,
                &doses,
                scene.pattern.dose,
                scale,
                &labels,
            ));
            picked.push(format!(
                "{mode} on {p}: {name} (MSE {:.4}, median {median:.4})",
                best.values["mse_bbox"].unwrap_or(f64::NAN)
            ));
        }
    }
    let png = grid(&tiles, pats.len(), 8, [20, 20, 22]).to_png();
    let caption = format!(
        "Per mode (rows) and pattern (columns), the final dose map of the trial whose MSE in the \
         target box is nearest the condition's median, read from its recording (the whole atlas; \
         target texels blue, green at the target dose T, red overdosed; the others white when \
         dry, red from 2 T): {}.",
        picked.join("; ")
    );
    Ok((png, caption))
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

fn num(x: f64) -> String {
    if !x.is_finite() {
        "–".into()
    } else if x != 0.0 && x.abs() < 1e-3 {
        format!("{x:.2e}")
    } else {
        format!("{x:.4}")
    }
}

/// A comparison as an HTML table: the medians, the Friedman test, the pairs.
fn comparison_html(c: &Comparison, modes: &[String]) -> String {
    let mut s = String::from("<table><tr><th>median</th>");
    for m in modes {
        let _ = write!(s, "<th>{}</th>", esc(m));
    }
    s += "</tr><tr><td></td>";
    for m in modes {
        let _ = write!(s, "<td>{}</td>", c.median.get(m).map_or("–".into(), |v| num(*v)));
    }
    s += "</tr></table>";
    match &c.friedman {
        Some(f) => {
            let _ = write!(
                s,
                "<p>Friedman χ²({}) = {}, p = {}, Kendall's W = {}, n = {}</p>",
                f.df,
                num(f.statistic),
                num(f.p),
                num(f.kendall_w),
                f.n
            );
        }
        None => s += "<p>No Friedman test (it needs three modes and a participant with each).</p>",
    }
    if !c.pairwise.is_empty() {
        s += "<table><tr><th>pair</th><th>W</th><th>p</th><th>p (Holm)</th><th>r</th><th>n</th></tr>";
        for w in &c.pairwise {
            let _ = write!(
                s,
                "<tr><td>{} – {}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                esc(&w.a),
                esc(&w.b),
                num(w.statistic),
                num(w.p),
                num(w.p_holm),
                num(w.r),
                w.n
            );
        }
        s += "</table>";
    }
    if !c.excluded.is_empty() && !c.median.is_empty() {
        let _ = write!(
            s,
            "<p class=\"excl\">Left out (no value for some mode): participant {}.</p>",
            esc(&c.excluded.join(", "))
        );
    }
    s
}

/// What the three time bases say, as a table and a sentence per basis: the medians per mode
/// (over all trials on which it is defined), how many trials it leaves undefined, the Friedman
/// p, and whether manual is the quickest (the seed: "little time difference, manual quickest").
fn time_bases_html(input: &Input<'_>) -> String {
    let mut s = String::from("<table><tr><th>basis</th>");
    for m in input.modes {
        let _ = write!(s, "<th>{} median (s)</th>", esc(m));
    }
    s += "<th>undefined</th><th>Friedman p</th><th>quickest</th></tr>";
    for basis in TimeBasis::ALL {
        let col = time_column(basis);
        let medians: Vec<Option<f64>> = input
            .modes
            .iter()
            .map(|m| {
                let v: Vec<f64> = input
                    .trials
                    .iter()
                    .filter(|t| t.mode == *m)
                    .filter_map(|t| t.values[col])
                    .collect();
                (!v.is_empty()).then(|| holospray::domain::stats::median(&v))
            })
            .collect();
        let undefined = input.trials.iter().filter(|t| t.values[col].is_none()).count();
        let p = input.stats.metrics.get(col).and_then(|m| m.all.friedman.as_ref()).map(|f| f.p);
        let quickest = input
            .modes
            .iter()
            .zip(&medians)
            .filter_map(|(m, v)| v.map(|v| (m, v)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map_or("–".to_string(), |(m, _)| m.clone());
        let _ = write!(
            s,
            "<tr><td>{}{}</td>",
            basis.name(),
            if basis == input.basis { " (chosen)" } else { "" }
        );
        for v in &medians {
            let _ = write!(s, "<td>{}</td>", v.map_or("–".into(), |v| format!("{v:.2}")));
        }
        let _ = write!(
            s,
            "<td>{undefined} of {}</td><td>{}</td><td>{}</td></tr>",
            input.trials.len(),
            p.map_or("–".into(), num),
            esc(&quickest)
        );
    }
    s += "</table>";
    s
}

/// The whole page.
#[must_use]
pub fn html(input: &Input<'_>, figures: &[Figure], missing: &[String]) -> String {
    use base64::Engine as _;
    let people: std::collections::BTreeSet<&str> =
        input.trials.iter().map(|t| t.participant.as_str()).collect();
    let mut s = String::new();
    s += "<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
          <title>holospray analysis</title><style>\
          body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}\
          h1{font-size:1.6em}h2{margin-top:2em;border-bottom:1px solid #ccc}\
          table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ccc;padding:.2em .6em;text-align:right}\
          th{background:#f3f3f3}figure{margin:1.5em 0}figure img{max-width:100%;border:1px solid #ddd}\
          figcaption{font-size:.9em;color:#444}.excl{color:#8a4b00}.row{display:flex;gap:1em;flex-wrap:wrap}\
          .row figure{flex:1 1 300px}code{background:#f3f3f3;padding:0 .2em}\
          </style></head><body>\n";
    let _ = write!(
        s,
        "<h1>Analysis of {}</h1>\n<p>{} scored trials of {} participants, modes {}. Made by \
         <code>{}</code> with holospray {}. The 10 to 90 % time is taken on the basis \
         <b>{}</b> ({}).</p>\n",
        esc(&input.dir.display().to_string()),
        input.trials.len(),
        people.len(),
        esc(&input.modes.join(", ")),
        esc(&input.command),
        holospray::VERSION,
        input.basis.name(),
        input.basis.describe()
    );
    s += "<h2>Left out, and what is missing</h2>\n<ul>";
    let _ = write!(
        s,
        "<li>Rows of trials.csv not scored: {} practice, {} superseded (run again), {} \
         interrupted.</li>",
        input.skipped.practice, input.skipped.superseded, input.skipped.interrupted
    );
    for n in input.notes.iter().chain(missing) {
        let _ = write!(s, "<li>{}</li>", esc(n));
    }
    s += "</ul>\n";
    s += "<h2>Figures</h2>\n";
    let embed = |f: &Figure| {
        format!(
            "<figure id=\"{}\"><img alt=\"{}\" src=\"data:image/png;base64,{}\"><figcaption><b>{}</b> {} \
             (<code>analysis/{}</code>)</figcaption></figure>\n",
            esc(f.file.trim_end_matches(".png")),
            esc(&f.title),
            base64::engine::general_purpose::STANDARD.encode(&f.png),
            esc(&f.title),
            esc(&f.caption),
            esc(&f.file)
        )
    };
    let (times, others): (Vec<&Figure>, Vec<&Figure>) =
        figures.iter().partition(|f| f.file.starts_with("fig6_"));
    for f in others.iter().filter(|f| f.file.starts_with("fig5")) {
        s += &embed(f);
    }
    if let Some((chosen, rest)) = times.split_first() {
        s += &embed(chosen);
        s += "<h3>The three time bases side by side</h3>\n";
        s += &time_bases_html(input);
        s += "<div class=\"row\">";
        for f in rest {
            s += &embed(f);
        }
        s += "</div>\n";
    }
    for f in others.iter().filter(|f| !f.file.starts_with("fig5")) {
        s += &embed(f);
    }
    s += "<h2>Statistics</h2>\n<p>Per metric, the modes compared within participants: a \
          participant's value for a mode is the mean of that mode's scored trials on which the \
          metric is defined; the Friedman test with Kendall's W, and the Wilcoxon signed-rank \
          test of each pair (two-sided, zero differences dropped as SciPy's default does) with \
          Holm's correction and r = z / √n (positive: the first mode higher). The same numbers \
          are in <code>analysis/stats.json</code>.</p>\n";
    for metric in METRICS {
        let Some(m) = input.stats.metrics.get(metric) else { continue };
        let _ = write!(s, "<h3 id=\"{metric}\">{metric}</h3>\n<h4>All patterns</h4>");
        s += &comparison_html(&m.all, input.modes);
        for (p, c) in &m.by_pattern {
            let _ = write!(s, "<h4>{} (one trial per participant and mode)</h4>", esc(p));
            s += &comparison_html(c, input.modes);
        }
    }
    s += "</body></html>\n";
    s
}
