//! A run directory's three files as the report uses them, parsed from text (reading the files
//! is [`super::load`]'s). The trajectory is kept column-wise: the plots take whole columns, the
//! body views one row's present ticks.

use std::path::{Path, PathBuf};

use super::error::ReportError;
use crate::record::RunSummary;
use crate::record::scene::{Scene, ScenePoser};
use crate::tick::Behaviors;

/// `trajectory.csv`, column-wise, in the scene's servo order.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// The servos' axis names (`<joint>_<k>`), from the `<axis>_rad` columns.
    pub axis_names: Vec<String>,
    /// Scheduled time of each row, s.
    pub t_s: Vec<f64>,
    /// How late each cycle started, µs.
    pub lateness_us: Vec<f64>,
    /// Commanded angle per servo (outer) per row (inner), radians.
    pub commanded_rad: Vec<Vec<f64>>,
    /// Present ticks, row-major: row `r`'s servos are `present[r * n .. (r + 1) * n]`.
    pub present: Vec<i32>,
    /// Behaviour layers active in each row.
    pub behaviors: Vec<Behaviors>,
    /// Smallest body–hazard distance per row, metres (NaN: no hazards).
    pub min_hazard_m: Vec<f64>,
    /// The root translation per row, metres.
    pub root_m: Vec<[f64; 3]>,
    /// Read, compute and write time per row, µs (`None` for runs logged before the columns).
    pub phase_us: Option<Vec<[f64; 3]>>,
}

/// Everything a report is made from.
#[derive(Debug, Clone)]
pub struct RunData {
    /// The run directory.
    pub dir: PathBuf,
    /// `scene.json`.
    pub scene: Scene,
    /// `trajectory.csv`.
    pub trajectory: Trajectory,
    /// `summary.json`.
    pub summary: RunSummary,
}

impl RunData {
    /// A poser of the scene's puppet (the scene is checked when it is parsed, and again by
    /// [`super::write_report_of`] before anything is drawn).
    pub(crate) fn poser(&self) -> ScenePoser {
        self.scene.poser().expect("the scene was checked before drawing")
    }
}

impl Trajectory {
    /// Rows.
    #[must_use]
    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    /// Whether there are no rows.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    /// Servos per row.
    #[must_use]
    pub fn servos(&self) -> usize {
        self.axis_names.len()
    }

    /// Whether it has rows, every column as many, and `servos` servos.
    pub(crate) fn is_consistent(&self, servos: usize) -> bool {
        let n = self.len();
        n > 0
            && self.servos() == servos
            && self.present.len() == n * servos
            && self.commanded_rad.len() == servos
            && self.commanded_rad.iter().all(|c| c.len() == n)
            && [self.lateness_us.len(), self.behaviors.len(), self.min_hazard_m.len(), self.root_m.len()]
                .iter()
                .all(|&l| l == n)
            && self.phase_us.as_ref().is_none_or(|p| p.len() == n)
    }

    /// Row `r`'s present ticks.
    #[must_use]
    pub fn present_row(&self, r: usize) -> &[i32] {
        let n = self.servos();
        &self.present[r * n..(r + 1) * n]
    }

    /// The row nearest in time to `t_s` (the first or last outside the run).
    #[must_use]
    pub fn row_at(&self, t_s: f64) -> usize {
        let k = self.t_s.partition_point(|&t| t < t_s);
        if k == 0 {
            return 0;
        }
        if k >= self.len() {
            return self.len() - 1;
        }
        if (self.t_s[k] - t_s).abs() < (t_s - self.t_s[k - 1]).abs() { k } else { k - 1 }
    }
}

/// Parses `scene.json`; `path` names it in errors.
pub fn parse_scene(text: &str, path: &Path) -> Result<Scene, ReportError> {
    let scene: Scene = serde_json::from_str(text).map_err(|e| ReportError::json(path.to_owned(), &e))?;
    scene.poser().map_err(|source| ReportError::Scene { path: path.to_owned(), source })?;
    Ok(scene)
}

/// Parses `summary.json`; `path` names it in errors.
pub fn parse_summary(text: &str, path: &Path) -> Result<RunSummary, ReportError> {
    serde_json::from_str(text).map_err(|e| ReportError::json(path.to_owned(), &e))
}

/// Parses `trajectory.csv` for the scene's servos; `path` names it in errors.
pub fn parse_trajectory(text: &str, scene: &Scene, path: &Path) -> Result<Trajectory, ReportError> {
    let err = |line: usize, what: String| ReportError::Csv { path: path.to_owned(), line, what };
    // Every row the recorder writes ends in a newline: text after the last one is a row cut off.
    let body = match text.rfind('\n') {
        Some(k) if k + 1 == text.len() => &text[..k],
        _ if text.is_empty() => "",
        _ => {
            let line = text.matches('\n').count() + 1;
            return Err(err(line, "the last line has no line end (a truncated file?)".into()));
        }
    };
    let mut lines = body.split('\n');
    let header: Vec<&str> = lines.next().unwrap_or("").trim_end_matches('\r').split(',').collect();
    let col = |name: &str| -> Result<usize, ReportError> {
        header.iter().position(|h| *h == name).ok_or_else(|| err(1, format!("no column {name}")))
    };
    let n = scene.servos.len();
    // The axis columns follow lateness_us in config order, one per servo.
    let first_axis = col("lateness_us")? + 1;
    let mut axis_names = Vec::with_capacity(n);
    for k in 0..n {
        match header.get(first_axis + k).and_then(|h| h.strip_suffix("_rad")) {
            Some(name) => axis_names.push(name.to_owned()),
            None => {
                return Err(err(
                    1,
                    format!(
                        "column {} should be servo {}'s commanded angle `<axis>_rad` (scene.json lists {n} servos)",
                        first_axis + k + 1,
                        scene.servos[k].id
                    ),
                ));
            }
        }
    }
    let present_cols =
        scene.servos.iter().map(|s| col(&format!("present_{}", s.id))).collect::<Result<Vec<_>, _>>()?;
    let (tick, t, late, beh, dist) =
        (col("tick")?, col("t_s")?, col("lateness_us")?, col("behaviors")?, col("min_hazard_distance_m")?);
    let root = [col("root_x_m")?, col("root_y_m")?, col("root_z_m")?];
    let phases = match (col("read_us"), col("compute_us"), col("write_us")) {
        (Ok(r), Ok(c), Ok(w)) => Some([r, c, w]),
        _ => None,
    };

    let mut out = Trajectory {
        axis_names,
        t_s: Vec::new(),
        lateness_us: Vec::new(),
        commanded_rad: vec![Vec::new(); n],
        present: Vec::new(),
        behaviors: Vec::new(),
        min_hazard_m: Vec::new(),
        root_m: Vec::new(),
        phase_us: phases.map(|_| Vec::new()),
    };
    let mut cells: Vec<&str> = Vec::with_capacity(header.len());
    for (k, raw) in lines.enumerate() {
        let line = k + 2;
        let raw = raw.trim_end_matches('\r');
        if raw.is_empty() {
            return Err(err(line, "empty line".into()));
        }
        cells.clear();
        cells.extend(raw.split(','));
        if cells.len() != header.len() {
            return Err(err(
                line,
                format!("{} cells, the header has {} (a truncated file?)", cells.len(), header.len()),
            ));
        }
        let num = |c: usize| -> Result<f64, ReportError> {
            cells[c].parse::<f64>().map_err(|_| err(line, format!("{}: not a number", header[c])))
        };
        let int = |c: usize| -> Result<i32, ReportError> {
            cells[c].parse::<i32>().map_err(|_| err(line, format!("{}: not a tick count", header[c])))
        };
        cells[tick].parse::<u64>().map_err(|_| err(line, "tick: not a tick number".into()))?;
        let t_s = num(t)?;
        if let Some(&prev) = out.t_s.last()
            && (t_s.is_nan() || t_s < prev)
        {
            return Err(err(line, format!("t_s {t_s} is before the previous row's {prev}")));
        }
        out.t_s.push(t_s);
        out.lateness_us.push(num(late)?);
        for (s, series) in out.commanded_rad.iter_mut().enumerate() {
            series.push(num(first_axis + s)?);
        }
        for &c in &present_cols {
            out.present.push(int(c)?);
        }
        out.behaviors.push(parse_behaviors(cells[beh]));
        out.min_hazard_m.push(if cells[dist].is_empty() { f64::NAN } else { num(dist)? });
        let finite = |c: usize| -> Result<f64, ReportError> {
            let v = num(c)?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(err(line, format!("{}: {v} is not a position", header[c])))
            }
        };
        out.root_m.push([finite(root[0])?, finite(root[1])?, finite(root[2])?]);
        if let (Some([r, c, w]), Some(v)) = (phases, out.phase_us.as_mut()) {
            v.push([num(r)?, num(c)?, num(w)?]);
        }
    }
    if out.is_empty() {
        return Err(err(2, "no rows: the run recorded no cycle".into()));
    }
    Ok(out)
}

/// The `behaviors` cell: layer names joined with `+`; names this build does not know are
/// skipped (a newer flinch may add layers).
fn parse_behaviors(cell: &str) -> Behaviors {
    const NAMES: [(&str, Behaviors); 11] = [
        ("rest", Behaviors::REST),
        ("clip", Behaviors::CLIP),
        ("walk", Behaviors::WALK),
        ("mocap", Behaviors::MOCAP),
        ("startup", Behaviors::STARTUP),
        ("weight_shift", Behaviors::WEIGHT_SHIFT),
        ("scratch", Behaviors::SCRATCH),
        ("reflex", Behaviors::REFLEX),
        ("fault_hold", Behaviors::FAULT_HOLD),
        ("estop", Behaviors::ESTOP),
        ("shutdown", Behaviors::SHUTDOWN),
    ];
    let mut b = Behaviors::default();
    for name in cell.split('+') {
        if let Some((_, flag)) = NAMES.iter().find(|(n, _)| *n == name) {
            b.insert(*flag);
        }
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::PuppetFile;

    fn scene() -> Scene {
        let puppet = PuppetFile::default_puppet(None).unwrap().puppet;
        Scene::new(&puppet, std::iter::empty())
    }

    /// A header and `rows` rows for `scene`, every servo at its offset.
    fn csv(scene: &Scene, rows: usize) -> String {
        let mut cols = vec!["tick".to_owned(), "t_s".into(), "lateness_us".into()];
        cols.extend(scene.servos.iter().map(|s| format!("{}_{}_rad", s.joint, s.id)));
        cols.extend(scene.servos.iter().map(|s| format!("goal_{}", s.id)));
        cols.extend(scene.servos.iter().map(|s| format!("present_{}", s.id)));
        cols.extend(
            [
                "behaviors",
                "min_hazard_distance_m",
                "root_x_m",
                "root_y_m",
                "root_z_m",
                "read_ok",
                "delivered",
                "read_us",
                "compute_us",
                "write_us",
            ]
            .map(str::to_owned),
        );
        let mut text = cols.join(",") + "\n";
        for r in 0..rows {
            let mut cells = vec![r.to_string(), format!("{}", r as f64 * 0.01), "3.5".into()];
            cells.extend(scene.servos.iter().map(|_| "0.25".to_owned()));
            cells.extend(scene.servos.iter().map(|s| s.offset_ticks.to_string()));
            cells.extend(scene.servos.iter().map(|s| (s.offset_ticks + r as i32).to_string()));
            cells.extend(
                [
                    "walk+reflex",
                    if r == 0 { "" } else { "0.125" },
                    "0.01",
                    "0",
                    "-0.02",
                    "1",
                    "1",
                    "10",
                    "20",
                    "30",
                ]
                .map(str::to_owned),
            );
            text += &(cells.join(",") + "\n");
        }
        text
    }

    #[test]
    fn a_trajectory_reads_back_column_wise() {
        let scene = scene();
        let t = parse_trajectory(&csv(&scene, 5), &scene, Path::new("t.csv")).unwrap();
        assert_eq!(t.len(), 5);
        assert_eq!(t.servos(), scene.servos.len());
        assert_eq!(t.t_s[3], 0.03);
        assert_eq!(t.commanded_rad[2][4], 0.25);
        assert_eq!(t.present_row(4)[0], scene.servos[0].offset_ticks + 4);
        assert!(t.min_hazard_m[0].is_nan(), "an empty distance is no hazard");
        assert_eq!(t.min_hazard_m[1], 0.125);
        assert_eq!(t.root_m[2], [0.01, 0.0, -0.02]);
        assert!(t.behaviors[0].contains(Behaviors::REFLEX) && t.behaviors[0].contains(Behaviors::WALK));
        assert_eq!(t.phase_us.as_ref().unwrap()[1], [10.0, 20.0, 30.0]);
        assert_eq!((t.row_at(-1.0), t.row_at(0.026), t.row_at(0.024), t.row_at(9.0)), (0, 3, 2, 4));
    }

    #[test]
    fn malformed_trajectories_name_the_line() {
        let scene = scene();
        let path = Path::new("run/trajectory.csv");
        let text = csv(&scene, 4);
        // Cut in the middle of the last row.
        let cut = &text[..text.len() - 9];
        let e = parse_trajectory(cut, &scene, path).unwrap_err().to_string();
        assert!(e.starts_with("run/trajectory.csv:5: ") && e.contains("a truncated file?"), "{e}");

        let bad = text.replacen("\n2,0.02,3.5,", "\n2,0.02,x,", 1);
        let e = parse_trajectory(&bad, &scene, path).unwrap_err().to_string();
        assert_eq!(e, "run/trajectory.csv:4: lateness_us: not a number");

        let header_only = text.lines().next().unwrap().to_owned() + "\n";
        let e = parse_trajectory(&header_only, &scene, path).unwrap_err().to_string();
        assert_eq!(e, "run/trajectory.csv:2: no rows: the run recorded no cycle");

        let e = parse_trajectory("", &scene, path).unwrap_err().to_string();
        assert_eq!(e, "run/trajectory.csv:1: no column lateness_us");

        let id = scene.servos[3].id;
        let renamed = text.replacen(&format!(",present_{id},"), ",present_x,", 1);
        let e = parse_trajectory(&renamed, &scene, path).unwrap_err().to_string();
        assert_eq!(e, format!("run/trajectory.csv:1: no column present_{id}"));
    }

    #[test]
    fn malformed_json_names_line_and_column() {
        let e = parse_summary("{\n  \"ticks\": tru", Path::new("s.json")).unwrap_err().to_string();
        assert!(e.starts_with("s.json:2:"), "{e}");
        let e = parse_scene("[1, 2]", Path::new("scene.json")).unwrap_err().to_string();
        assert!(e.starts_with("scene.json:1:"), "{e}");
        let mut s = scene();
        s.joints.pop();
        let e = parse_scene(&serde_json::to_string(&s).unwrap(), Path::new("scene.json")).unwrap_err();
        assert_eq!(e.to_string(), "scene.json: scene: 17 joints listed, LOA-1 has 18");
    }

    #[test]
    fn unknown_behaviours_are_skipped() {
        let b = parse_behaviors("walk+levitate+scratch");
        assert!(b.contains(Behaviors::WALK) && b.contains(Behaviors::SCRATCH));
        assert_eq!(parse_behaviors(""), Behaviors::default());
    }
}
