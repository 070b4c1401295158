//! The suite report for people (`odoless run DIR --html report.html`): one self-contained page
//! — the pictures are embedded as `data:` URIs — with the suite's table, and for each scenario
//! its description, its picture and animation, its figures and its expectations.
//!
//! The page knows only what the runs wrote (the reports and the pictures in their folders); a
//! picture that is missing is said to be missing rather than failing the page. A small script
//! marks the page once every picture has loaded and decoded to a size (`data-images-decoded`
//! on `<body>`), so a headless browser can tell a page that renders from one that does not.

use crate::output::{self, OutputError};
use crate::scenario::report::{RunReport, SuiteCase};
use base64::Engine as _;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One case of the page: the suite's case, the scenario's description and the folder its run
/// wrote (for the pictures).
pub struct HtmlCase<'a> {
    /// The case (a run, or a file that could not run).
    pub case: &'a SuiteCase,
    /// The scenario's description (empty when unknown).
    pub description: String,
    /// The run's output folder, holding `map.png` and `run.gif`.
    pub out_dir: Option<PathBuf>,
}

/// Writes the page to `path`.
pub fn write_suite_html(path: &Path, cases: &[HtmlCase<'_>]) -> Result<(), OutputError> {
    output::write(path, suite_html(cases))
}

/// Escapes text for HTML.
fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The CSS class of a verdict.
fn verdict_class(verdict: &str) -> &'static str {
    match verdict {
        "PASS" => "pass",
        "FAIL" => "fail",
        "KNOWN FAILURE" => "known",
        "FIXED" => "fixed",
        _ => "error",
    }
}

/// An `<img>` of a file in `dir` as a data: URI, or a note that it is missing.
fn embedded(dir: Option<&Path>, file: &str, mime: &str, alt: &str) -> String {
    match dir
        .map(|d| d.join(file))
        .and_then(|p| std::fs::read(p).ok())
    {
        Some(bytes) => format!(
            "<figure><img class=\"picture\" alt=\"{}\" src=\"data:{mime};base64,{}\"><figcaption>{}</figcaption></figure>",
            esc(alt),
            base64::engine::general_purpose::STANDARD.encode(bytes),
            esc(file)
        ),
        None => format!("<p class=\"missing\">no {} (not written)</p>", esc(file)),
    }
}

/// The anchor of a scenario's section.
fn anchor(name: &str) -> String {
    name.chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect()
}

/// The figures of a run, as a definition list.
fn figures(r: &RunReport) -> String {
    let mut rows: Vec<(&str, String)> = vec![
        ("outcome", format!("{} — {}", r.outcome.as_str(), r.message)),
        ("goals", format!("{}/{}", r.goals_reached, r.goals_total)),
        (
            "SLAM ATE",
            format!(
                "{:.1} mm RMSE, {:.1} mm max",
                r.ate_rmse_m * 1000.0,
                r.ate_max_m * 1000.0
            ),
        ),
        ("heading RMSE", format!("{:.3}°", r.heading_rmse_deg)),
        (
            "time",
            format!(
                "{:.1} s simulated, {:.2} s wall ({}× real time)",
                r.sim_time_s,
                r.wall_time_s,
                crate::scenario::report::factor(r.realtime_factor)
            ),
        ),
        ("driven", format!("{:.2} m", r.path_length_m)),
        (
            "min clearance",
            format!("{:.0} mm", r.min_clearance_m * 1000.0),
        ),
        (
            "collisions",
            format!(
                "{} (struck standing still: {})",
                r.collisions, r.struck_while_still
            ),
        ),
        (
            "plans",
            format!(
                "{} ({} replans, {} around movers)",
                r.plans, r.replans, r.mover_replans
            ),
        ),
        (
            "scans",
            format!("{} ({} uncertain)", r.scans, r.uncertain_scans),
        ),
        ("seed", r.seed.to_string()),
    ];
    if r.movers_tracked > 0 {
        rows.push((
            "movers",
            format!(
                "{} tracked; waited {} scans, stepped aside {} times",
                r.movers_tracked, r.yields, r.evasions
            ),
        ));
    }
    if let Some(o) = r.optimised_ate_rmse_m {
        rows.push(("optimised ATE", format!("{:.1} mm RMSE", o * 1000.0)));
    }
    if let Some(k) = &r.known_failure {
        rows.push(("known failure", k.clone()));
    }
    let mut s = String::from("<dl class=\"figures\">");
    for (k, v) in rows {
        let _ = write!(s, "<dt>{}</dt><dd>{}</dd>", esc(k), esc(&v));
    }
    s.push_str("</dl>");
    s
}

/// The expectations and whether they held.
fn expectations(r: &RunReport) -> String {
    let mut s = String::from(
        "<table class=\"checks\"><thead><tr><th>expectation</th><th>held</th><th>measured</th></tr></thead><tbody>",
    );
    for c in &r.checks {
        let _ = write!(
            s,
            "<tr class=\"{}\"><td>{}</td><td>{}</td><td>{}</td></tr>",
            if c.ok { "ok" } else { "not-ok" },
            esc(&c.name),
            if c.ok { "✓ yes" } else { "✗ no" },
            esc(&c.detail)
        );
    }
    s.push_str("</tbody></table>");
    s
}

/// The page.
pub fn suite_html(cases: &[HtmlCase<'_>]) -> String {
    let reports: Vec<&RunReport> = cases.iter().filter_map(|c| c.case.report()).collect();
    let count = |v: &str| reports.iter().filter(|r| r.verdict() == v).count();
    let errors = cases.len() - reports.len();
    let mut h = String::from(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\
         <title>odoless suite report</title><style>",
    );
    h.push_str(STYLE);
    h.push_str("</style></head>\n<body data-images-decoded=\"pending\">\n");
    let _ = writeln!(
        h,
        "<h1>odoless suite report</h1>\n<p class=\"totals\">{} scenarios: <span class=\"badge pass\">{} passed</span> <span class=\"badge fail\">{} failed</span> <span class=\"badge known\">{} known failures</span> <span class=\"badge fixed\">{} fixed</span> <span class=\"badge error\">{} could not run</span> · {:.1} s simulated, {:.1} s wall</p>",
        cases.len(),
        count("PASS"),
        count("FAIL"),
        count("KNOWN FAILURE"),
        count("FIXED"),
        errors,
        reports.iter().map(|r| r.sim_time_s).sum::<f64>(),
        reports.iter().map(|r| r.wall_time_s).sum::<f64>()
    );
    h.push_str(
        "<table class=\"suite\"><thead><tr><th>scenario</th><th>verdict</th><th>outcome</th>\
         <th>goals</th><th>ATE mm</th><th>heading °</th><th>sim s</th><th>wall s</th>\
         <th>collisions</th><th>struck</th><th>replans</th><th>movers</th>\
         <th>clearance mm</th></tr></thead><tbody>\n",
    );
    for c in cases {
        match c.case {
            SuiteCase::Ran(r) => {
                let _ = writeln!(
                    h,
                    "<tr class=\"case\" data-scenario=\"{name}\" data-verdict=\"{v}\"><td><a href=\"#{a}\">{name}</a></td><td><span class=\"badge {cls}\">{v}</span></td><td>{}</td><td>{}/{}</td><td>{:.1}</td><td>{:.3}</td><td>{:.1}</td><td>{:.2}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.0}</td></tr>",
                    esc(r.outcome.as_str()),
                    r.goals_reached,
                    r.goals_total,
                    r.ate_rmse_m * 1000.0,
                    r.heading_rmse_deg,
                    r.sim_time_s,
                    r.wall_time_s,
                    r.collisions,
                    r.struck_while_still,
                    r.replans,
                    r.movers_tracked,
                    r.min_clearance_m * 1000.0,
                    name = esc(&r.scenario),
                    a = anchor(&r.scenario),
                    v = r.verdict(),
                    cls = verdict_class(r.verdict()),
                );
            }
            SuiteCase::Errored { name, message, .. } => {
                let _ = writeln!(
                    h,
                    "<tr class=\"case\" data-scenario=\"{n}\" data-verdict=\"ERROR\"><td><a href=\"#{a}\">{n}</a></td><td><span class=\"badge error\">ERROR</span></td><td colspan=\"11\">{}</td></tr>",
                    esc(message),
                    n = esc(name),
                    a = anchor(name),
                );
            }
        }
    }
    h.push_str("</tbody></table>\n");
    for c in cases {
        match c.case {
            SuiteCase::Ran(r) => {
                let dir = c.out_dir.as_deref();
                let _ = writeln!(
                    h,
                    "<section class=\"scenario\" id=\"{}\"><h2>{} <span class=\"badge {}\">{}</span></h2><p class=\"description\">{}</p><p class=\"file\">{}</p><div class=\"pictures\">{}{}</div><div class=\"details\"><div><h3>Figures</h3>{}</div><div><h3>Expectations</h3>{}</div></div></section>",
                    anchor(&r.scenario),
                    esc(&r.scenario),
                    verdict_class(r.verdict()),
                    r.verdict(),
                    esc(&c.description),
                    esc(&r.file),
                    embedded(dir, "map.png", "image/png", &format!("{} map", r.scenario)),
                    embedded(
                        dir,
                        "run.gif",
                        "image/gif",
                        &format!("{} animation", r.scenario)
                    ),
                    figures(r),
                    expectations(r)
                );
            }
            SuiteCase::Errored {
                name,
                file,
                message,
            } => {
                let _ = writeln!(
                    h,
                    "<section class=\"scenario\" id=\"{}\"><h2>{} <span class=\"badge error\">ERROR</span></h2><p class=\"file\">{}</p><pre class=\"error\">{}</pre></section>",
                    anchor(name),
                    esc(name),
                    esc(file),
                    esc(message)
                );
            }
        }
    }
    h.push_str("<script>");
    h.push_str(SCRIPT);
    h.push_str("</script>\n</body></html>\n");
    h
}

const STYLE: &str = "body{font-family:system-ui,-apple-system,'DejaVu Sans',sans-serif;margin:24px;color:#222;max-width:1500px}\
h1{margin:0 0 8px}h2{margin:32px 0 4px;border-top:1px solid #ccc;padding-top:16px}\
table{border-collapse:collapse;font-size:14px}th,td{padding:4px 8px;border-bottom:1px solid #ddd;text-align:right}\
th:first-child,td:first-child{text-align:left}thead th{background:#f0f0f0}\
table.suite tbody tr:nth-child(even){background:#fafafa}\
.badge{display:inline-block;padding:1px 7px;border-radius:9px;font-size:13px;font-weight:600;color:#fff}\
.pass{background:#1a8f3c}.fail{background:#c62828}.known{background:#e08a00}.fixed{background:#1e5fd6}.error{background:#6d1b1b}\
.pictures{display:flex;flex-wrap:wrap;gap:16px;align-items:flex-start}figure{margin:0}\
img.picture{max-width:100%;height:auto;border:1px solid #ddd}figcaption{font-size:12px;color:#666}\
.details{display:flex;flex-wrap:wrap;gap:32px}dl.figures{display:grid;grid-template-columns:max-content auto;gap:2px 12px;font-size:14px}\
dt{font-weight:600}dd{margin:0}table.checks td{text-align:left}tr.not-ok{background:#fde8e8}\
.description{font-style:italic}.file{font-size:12px;color:#666}pre.error{background:#fde8e8;padding:8px}.missing{color:#a00}";

/// Marks `<body data-images-decoded>` with the number of pictures once the page has loaded
/// and every picture has decoded to a size (`naturalWidth > 0`), or with `failed: <alt>` for
/// the first that did not.
const SCRIPT: &str = "(function(){function mark(){var imgs=Array.prototype.slice.call(document.images);\
var bad=imgs.filter(function(i){return !(i.complete&&i.naturalWidth>0);});\
document.body.setAttribute('data-images-decoded',bad.length?'failed: '+bad[0].alt:String(imgs.length));}\
if(document.readyState==='complete'){mark();}else{window.addEventListener('load',mark);}})();";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_errored_case_is_a_row_and_text_is_escaped() {
        let case = SuiteCase::Errored {
            name: "bad<1>".into(),
            file: "x/bad.toml".into(),
            message: "line 3: key \"speed\" & more".into(),
        };
        let page = suite_html(&[HtmlCase {
            case: &case,
            description: String::new(),
            out_dir: None,
        }]);
        assert!(page.contains("data-scenario=\"bad&lt;1&gt;\" data-verdict=\"ERROR\""));
        assert!(page.contains("key &quot;speed&quot; &amp; more"));
        assert!(!page.contains("bad<1>"));
        assert!(page.contains("1 could not run"));
    }
}
