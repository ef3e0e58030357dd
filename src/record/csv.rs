//! `trajectory.csv`: one row per executed cycle.
//!
//! Columns, in order: `tick`, `t_s`, `lateness_us`, `<axis>_rad` per servo axis (commanded
//! angle), `goal_<id>` per servo, `present_<id>` per servo (ticks), `behaviors` (active layers
//! joined with `+`), `min_hazard_distance_m`, `root_x_m`, `root_y_m`, `root_z_m` (the humanoid
//! root's translation: the pelvis over the planted feet during weight shifts), `read_ok` (1 when
//! this cycle's read succeeded, else the `present_` cells hold older values) and `delivered`
//! (1 when this cycle's goals went out on the bus, 0 when the write failed or the bus was lost,
//! empty when there were no goals), then `read_us`, `compute_us`, `write_us` (the cycle's time
//! reading, computing and writing, from the loop's clock: the simulated one under `--fast`, so
//! they repeat too). Servos are in config order.
//!
//! Numbers are written with Rust's `Display`: integers plainly, floats as the shortest decimal
//! that parses back to the same `f64`, never in exponent form (`0.0005`, `-0`, `NaN`), so equal
//! samples give equal bytes on every platform. A cell is empty for a servo without a goal and for
//! a non-finite hazard distance (no hazards). No field is quoted: the header refuses names with
//! commas, quotes or line breaks, and nothing else written contains them.

use std::fmt::Write as _;
use std::io::Write;
use std::path::PathBuf;

use super::RecordError;
use super::sample::{RunInfo, Sample};

/// The column names of a run, in order.
#[must_use]
pub fn columns(info: &RunInfo) -> Vec<String> {
    let mut cols = vec!["tick".to_owned(), "t_s".to_owned(), "lateness_us".to_owned()];
    cols.extend(info.axis_names.iter().map(|a| format!("{a}_rad")));
    cols.extend(info.servo_ids.iter().map(|id| format!("goal_{id}")));
    cols.extend(info.servo_ids.iter().map(|id| format!("present_{id}")));
    cols.push("behaviors".to_owned());
    cols.push("min_hazard_distance_m".to_owned());
    cols.extend(["root_x_m", "root_y_m", "root_z_m", "read_ok", "delivered"].map(str::to_owned));
    // Appended after the original columns, so readers that index them keep working.
    cols.extend(["read_us", "compute_us", "write_us"].map(str::to_owned));
    cols
}

/// Writes `trajectory.csv` to `out`. Call [`CsvWriter::write_header`] once, then
/// [`CsvWriter::write_row`] per sample; [`CsvWriter::finish`] flushes.
pub struct CsvWriter<W: Write> {
    out: W,
    /// The file, for error messages.
    path: PathBuf,
    /// The row being formatted, reused so a row allocates nothing once it has grown.
    line: String,
    /// Servos per row, once the header is written.
    n_servos: Option<usize>,
}

impl<W: Write> CsvWriter<W> {
    /// A writer to `out`; `path` names the file in error messages.
    pub fn new(out: W, path: impl Into<PathBuf>) -> CsvWriter<W> {
        CsvWriter { out, path: path.into(), line: String::with_capacity(4096), n_servos: None }
    }

    /// Writes the header. Fails on a column name that would need quoting, on a duplicate
    /// column, or on as many axis names as servos.
    pub fn write_header(&mut self, info: &RunInfo) -> Result<(), RecordError> {
        if info.axis_names.len() != info.servo_ids.len() {
            return Err(RecordError::AxisCount { axes: info.axis_names.len(), servos: info.servo_ids.len() });
        }
        let cols = columns(info);
        if let Some(bad) = cols.iter().find(|c| c.is_empty() || c.contains([',', '"', '\n', '\r'])) {
            return Err(RecordError::BadColumnName { path: self.path.clone(), name: bad.clone() });
        }
        let mut sorted: Vec<&String> = cols.iter().collect();
        sorted.sort();
        if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
            return Err(RecordError::DuplicateColumn { path: self.path.clone(), name: w[0].clone() });
        }
        self.line.clear();
        self.line.push_str(&cols.join(","));
        self.line.push('\n');
        self.flush_line()?;
        self.n_servos = Some(info.servo_ids.len());
        Ok(())
    }

    /// Writes one row.
    pub fn write_row(&mut self, s: &Sample) -> Result<(), RecordError> {
        let Some(n) = self.n_servos else {
            return Err(RecordError::SampleBeforeStart { tick: s.tick });
        };
        if usize::from(s.n_servos) != n {
            return Err(RecordError::ServoCount { tick: s.tick, got: s.n_servos, expected: n });
        }
        let line = &mut self.line;
        line.clear();
        push_int(line, s.tick);
        push_f64(line.push_comma(), s.t_s);
        push_f64(line.push_comma(), s.lateness_us);
        for &rad in &s.commanded_rad[..n] {
            push_f64(line.push_comma(), rad);
        }
        for goal in &s.goal[..n] {
            line.push(',');
            if let Some(goal) = *goal {
                push_int(line, goal);
            }
        }
        for &present in &s.present[..n] {
            push_int(line.push_comma(), present);
        }
        // Writing to a String cannot fail.
        let _ = write!(line, ",{},", s.behaviors);
        if s.min_hazard_distance_m.is_finite() {
            push_f64(line, s.min_hazard_distance_m);
        }
        for v in s.root_m {
            push_f64(line.push_comma(), v);
        }
        push_int(line.push_comma(), u8::from(s.read_ok));
        line.push(',');
        if let Some(delivered) = s.delivered {
            push_int(line, u8::from(delivered));
        }
        for v in s.phase_us {
            push_f64(line.push_comma(), v);
        }
        line.push('\n');
        self.flush_line()
    }

    fn flush_line(&mut self) -> Result<(), RecordError> {
        self.out
            .write_all(self.line.as_bytes())
            .map_err(|source| RecordError::Write { path: self.path.clone(), source })
    }

    /// Hands the rows written so far to the file (whole rows only: it is called between rows).
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.out.flush().map_err(|source| RecordError::Write { path: self.path.clone(), source })
    }

    /// Flushes and hands back the output.
    pub fn finish(mut self) -> Result<W, RecordError> {
        self.out.flush().map_err(|source| RecordError::Write { path: self.path.clone(), source })?;
        Ok(self.out)
    }
}

/// `,` then the cell.
trait PushComma {
    fn push_comma(&mut self) -> &mut Self;
}

impl PushComma for String {
    fn push_comma(&mut self) -> &mut String {
        self.push(',');
        self
    }
}

/// An integer as `Display` writes it.
fn push_int(line: &mut String, v: impl itoa::Integer) {
    line.push_str(itoa::Buffer::new().format(v));
}

/// `v` as `Display` writes it (the shortest decimal that parses back to `v`, never in exponent
/// form): zmij's shortest digits laid out positionally, formatting floats being most of the
/// CSV's cost. The two pick different digits only when `v` lies exactly halfway between two
/// shortest candidates (zmij rounds to even, `Display` up), which needs `v`'s exact decimal
/// expansion to be at most 18 digits long; such values, and the non-finite, go to `Display`.
fn push_f64(line: &mut String, v: f64) {
    // Whole numbers (zero most often) are their integer's digits.
    if v.fract() == 0.0 && v.abs() < 9e15 {
        if v.is_sign_negative() {
            line.push('-');
        }
        push_int(line, v.abs() as u64);
        return;
    }
    if !v.is_finite() || may_be_a_tie(v) {
        let _ = write!(line, "{v}");
        return;
    }
    let mut buf = zmij::Buffer::new();
    let text = buf.format_finite(v).as_bytes();
    let (negative, text) = match text.split_first() {
        Some((b'-', rest)) => (true, rest),
        _ => (false, text),
    };
    let (mantissa, exponent) = match text.iter().position(|&b| b == b'e') {
        Some(e) => (&text[..e], parse_exponent(&text[e + 1..])),
        None => (text, 0),
    };
    // The mantissa's digits without its point, and where the point goes among them.
    let mut digits = [0u8; 32];
    let mut len = 0;
    let mut point = None;
    for &b in mantissa {
        if b == b'.' {
            point = Some(len);
        } else {
            digits[len] = b;
            len += 1;
        }
    }
    let mut point = point.unwrap_or(len) as i32 + exponent;
    let leading = digits[..len].iter().take_while(|&&d| d == b'0').count();
    let digits = &digits[leading..len];
    point -= leading as i32;
    let digits = &digits[..digits.len() - digits.iter().rev().take_while(|&&d| d == b'0').count()];
    if negative {
        line.push('-');
    }
    if digits.is_empty() {
        line.push('0');
        return;
    }
    if point <= 0 {
        line.push_str("0.");
        line.extend(std::iter::repeat_n('0', point.unsigned_abs() as usize));
        line.push_str(ascii(digits));
    } else if point as usize >= digits.len() {
        line.push_str(ascii(digits));
        line.extend(std::iter::repeat_n('0', point as usize - digits.len()));
    } else {
        let (whole, fraction) = digits.split_at(point as usize);
        line.push_str(ascii(whole));
        line.push('.');
        line.push_str(ascii(fraction));
    }
}

/// Whether `v`'s exact decimal expansion could be 18 significant digits or fewer: it has `f`
/// digits after the point when its lowest set bit is worth 2^-f, of which about
/// log10(1/|v|) are leading zeros below 1. Conservative by a few digits.
fn may_be_a_tie(v: f64) -> bool {
    let bits = v.to_bits();
    let biased = ((bits >> 52) & 0x7FF) as i32;
    let (mantissa, exponent) = if biased == 0 {
        (bits & ((1 << 52) - 1), -1074)
    } else {
        ((bits & ((1 << 52) - 1)) | (1 << 52), biased - 1075)
    };
    if mantissa == 0 {
        return true;
    }
    // v = odd × 2^lowest.
    let lowest = exponent + mantissa.trailing_zeros() as i32;
    let fraction_digits = (-lowest).max(0);
    // Leading zeros after the point, at most: |v| ≥ 2^(exponent of its top bit).
    let top = exponent + 63 - mantissa.leading_zeros() as i32;
    let leading_zeros = if top < 0 { (-top * 31 + 99) / 100 } else { 0 };
    fraction_digits <= 20 + leading_zeros
}

fn ascii(digits: &[u8]) -> &str {
    std::str::from_utf8(digits).expect("digits are ASCII")
}

fn parse_exponent(text: &[u8]) -> i32 {
    let (sign, digits) = match text.split_first() {
        Some((b'-', rest)) => (-1, rest),
        Some((b'+', rest)) => (1, rest),
        _ => (1, text),
    };
    sign * digits.iter().fold(0i32, |n, &d| n * 10 + i32::from(d - b'0'))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::puppet::MAX_SERVOS;
    use crate::record::synthetic;
    use crate::tick::Behaviors;

    fn write(info: &RunInfo, samples: &[Sample]) -> Vec<u8> {
        let mut w = CsvWriter::new(Vec::new(), "trajectory.csv");
        w.write_header(info).unwrap();
        for s in samples {
            w.write_row(s).unwrap();
        }
        w.finish().unwrap()
    }

    /// Parses a cell the way a reader would: empty is `None`.
    fn cell(row: &[&str], col: usize) -> Option<f64> {
        let c = row[col];
        (!c.is_empty()).then(|| c.parse().unwrap())
    }

    #[test]
    fn numbers_as_display_writes_them() {
        let mut rng = crate::test_rng::XorShift::new(7);
        let mut specials = vec![
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.1,
            0.5,
            1e-7,
            1e21,
            1e22,
            123_456_789.0,
            f64::MAX,
            f64::MIN_POSITIVE,
        ];
        specials.extend([
            5e-324,
            0.000_123,
            1.5e300,
            2.0f64.powi(60),
            f64::NAN,
            f64::INFINITY,
            -f64::INFINITY,
        ]);
        let randoms: Vec<f64> = (0..200_000).map(|_| f64::from_bits(rng.next())).collect();
        let typical: Vec<f64> =
            (0..200_000).map(|_| (rng.unit() - 0.5) * 10f64.powi(rng.below(16) as i32 - 6)).collect();
        let mut line = String::new();
        for v in specials.into_iter().chain(randoms).chain(typical) {
            line.clear();
            push_f64(&mut line, v);
            assert_eq!(line, v.to_string(), "{:#x}", v.to_bits());
        }
        for v in [0i64, -1, 7, i64::MIN, i64::MAX] {
            line.clear();
            push_int(&mut line, v);
            assert_eq!(line, v.to_string());
        }
    }

    #[test]
    fn header_and_values_read_back() {
        let info = synthetic::info(6);
        let samples = synthetic::samples(&info, 3000);
        let text = String::from_utf8(write(&info, &samples)).unwrap();
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(
            header,
            [
                "tick",
                "t_s",
                "lateness_us",
                "l_shoulder_0_rad",
                "l_shoulder_1_rad",
                "l_elbow_0_rad",
                "r_shoulder_0_rad",
                "r_shoulder_1_rad",
                "r_elbow_0_rad",
                "goal_11",
                "goal_12",
                "goal_13",
                "goal_21",
                "goal_22",
                "goal_23",
                "present_11",
                "present_12",
                "present_13",
                "present_21",
                "present_22",
                "present_23",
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
        );
        let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
        assert_eq!(rows.len(), samples.len());
        let (mut gaps, mut empty_goals, mut empty_distances, mut undelivered) = (0, 0, 0, 0);
        let period = 1.0 / info.rate_hz;
        for (i, (row, s)) in rows.iter().zip(&samples).enumerate() {
            assert_eq!(row.len(), header.len(), "row {i}");
            assert_eq!(row[0], i.to_string(), "tick never skips");
            assert_eq!(cell(row, 1), Some(s.t_s), "t_s round-trips exactly");
            assert_eq!(cell(row, 2), Some(s.lateness_us));
            for k in 0..6 {
                assert_eq!(cell(row, 3 + k), Some(s.commanded_rad[k]));
                assert_eq!(cell(row, 9 + k), s.goal[k].map(f64::from));
                assert_eq!(cell(row, 15 + k), Some(f64::from(s.present[k])));
            }
            assert_eq!(row[21], s.behaviors.to_string());
            let d = cell(row, 22);
            if s.min_hazard_distance_m.is_finite() {
                assert_eq!(d, Some(s.min_hazard_distance_m));
            } else {
                assert_eq!(d, None);
                empty_distances += 1;
            }
            for k in 0..3 {
                assert_eq!(cell(row, 23 + k), Some(s.root_m[k]), "root {k} round-trips exactly");
            }
            assert_eq!(cell(row, 26), Some(f64::from(u8::from(s.read_ok))));
            assert_eq!(cell(row, 27), s.delivered.map(|d| f64::from(u8::from(d))));
            undelivered += usize::from(row[27] == "0");
            for k in 0..3 {
                assert_eq!(cell(row, 28 + k), Some(s.phase_us[k]), "phase {k}");
            }
            empty_goals += row[9..15].iter().filter(|c| c.is_empty()).count();
            if i > 0 && cell(row, 1).unwrap() - cell(&rows[i - 1], 1).unwrap() > 1.5 * period {
                gaps += 1;
            }
        }
        assert!(gaps > 5, "overruns show as gaps in t_s: {gaps}");
        assert!(empty_goals > 100, "{empty_goals} empty goal cells");
        assert!(empty_distances > 100, "{empty_distances} empty distances");
        assert_eq!(undelivered, 1, "the write of tick 700 failed");
        let last = rows.last().unwrap();
        assert_eq!(last[21], "shutdown");
        assert!(last[9..15].iter().all(|c| c.is_empty()), "torque off");
    }

    #[test]
    fn rows_are_formatted_exactly() {
        let info = synthetic::info(2);
        let mut s = Sample {
            tick: 7,
            t_s: 0.0035,
            lateness_us: 12.25,
            n_servos: 2,
            read_ok: true,
            behaviors: Behaviors(Behaviors::WALK.0 | Behaviors::REFLEX.0),
            min_hazard_distance_m: -0.015,
            ..Sample::default()
        };
        s.commanded_rad[0] = -0.0;
        s.commanded_rad[1] = 1e-7;
        s.goal[0] = Some(-12);
        s.present[0] = 2048;
        s.present[1] = 4095;
        s.root_m = [0.0125, -0.003, 0.0];
        let text = String::from_utf8(write(&info, &[s])).unwrap();
        assert_eq!(
            text.lines().nth(1).unwrap(),
            "7,0.0035,12.25,-0,0.0000001,-12,,2048,4095,walk+reflex,-0.015,0.0125,-0.003,0,1,,0,0,0"
        );
        s.behaviors = Behaviors::default();
        s.min_hazard_distance_m = f64::INFINITY;
        s.root_m = [0.0; 3];
        s.read_ok = false;
        s.delivered = Some(false);
        let text = String::from_utf8(write(&info, &[s])).unwrap();
        assert!(text.ends_with(",2048,4095,,,0,0,0,0,0,0,0,0\n"), "{text}");
    }

    #[test]
    fn same_stream_gives_same_bytes() {
        let info = synthetic::info(MAX_SERVOS);
        let samples = synthetic::samples(&info, 2000);
        assert_eq!(write(&info, &samples), write(&info, &samples));
    }

    #[test]
    fn refuses_names_that_need_quoting() {
        let mut info = synthetic::info(2);
        info.axis_names[1] = "l_shoulder,1".into();
        let err = CsvWriter::new(Vec::new(), "runs/x/trajectory.csv").write_header(&info).unwrap_err();
        assert_eq!(
            err.to_string(),
            "runs/x/trajectory.csv: column name \"l_shoulder,1_rad\" would need quoting"
        );
    }

    #[test]
    fn refuses_duplicate_columns_and_wrong_counts() {
        let mut info = synthetic::info(2);
        info.servo_ids[1] = info.servo_ids[0];
        let err = CsvWriter::new(Vec::new(), "t.csv").write_header(&info).unwrap_err();
        assert_eq!(err.to_string(), "t.csv: column \"goal_11\" appears twice");

        let mut info = synthetic::info(2);
        info.axis_names.pop();
        let err = CsvWriter::new(Vec::new(), "t.csv").write_header(&info).unwrap_err();
        assert_eq!(err.to_string(), "the run has 1 axis names for 2 servos");

        let info = synthetic::info(2);
        let mut w = CsvWriter::new(Vec::new(), "t.csv");
        let s = Sample { tick: 3, n_servos: 3, ..Sample::default() };
        assert!(matches!(w.write_row(&s), Err(RecordError::SampleBeforeStart { tick: 3 })));
        w.write_header(&info).unwrap();
        let err = w.write_row(&s).unwrap_err();
        assert_eq!(err.to_string(), "the sample of tick 3 has 3 servos, the run has 2");
    }
}
