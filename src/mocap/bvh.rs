//! BVH (Biovision Hierarchy) files: the skeleton (`HIERARCHY`) and the channel values per frame
//! (`MOTION`). Parsed from a `&str`, never panicking: malformed input is a [`BvhError`] with the
//! 1-based line it was found on.
//!
//! Semantics (as most exporters and Blender's importer read BVH): at rest every joint frame is
//! aligned with the file's world frame and a joint sits at its parent plus `OFFSET`. A joint's
//! local transform is `T · R₁ · R₂ · R₃`, the rotation channels multiplied in the order they are
//! listed (`Zrotation Yrotation Xrotation` is `Rz · Ry · Rx`), angles in degrees; position
//! channels, where present, replace the `OFFSET` as the joint's translation from its parent.

use std::collections::HashMap;
use std::fmt;

use glam::{DQuat, DVec3};

/// One channel of a joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    /// Translation along the file's X axis, file units.
    Xposition,
    /// Translation along the file's Y axis, file units.
    Yposition,
    /// Translation along the file's Z axis, file units.
    Zposition,
    /// Rotation about the X axis, degrees.
    Xrotation,
    /// Rotation about the Y axis, degrees.
    Yrotation,
    /// Rotation about the Z axis, degrees.
    Zrotation,
}

impl Channel {
    fn parse(word: &str) -> Option<Channel> {
        // Exporters differ in capitalisation (`XPOSITION`, `xrotation`).
        Some(match word.to_ascii_lowercase().as_str() {
            "xposition" => Channel::Xposition,
            "yposition" => Channel::Yposition,
            "zposition" => Channel::Zposition,
            "xrotation" => Channel::Xrotation,
            "yrotation" => Channel::Yrotation,
            "zrotation" => Channel::Zrotation,
            _ => return None,
        })
    }

    /// The channel's axis.
    #[must_use]
    pub(crate) fn axis(self) -> DVec3 {
        match self {
            Channel::Xposition | Channel::Xrotation => DVec3::X,
            Channel::Yposition | Channel::Yrotation => DVec3::Y,
            Channel::Zposition | Channel::Zrotation => DVec3::Z,
        }
    }

    #[must_use]
    pub(crate) fn is_rotation(self) -> bool {
        matches!(self, Channel::Xrotation | Channel::Yrotation | Channel::Zrotation)
    }
}

/// A joint of the hierarchy.
#[derive(Debug, Clone, PartialEq)]
pub struct BvhJoint {
    /// As spelled in the file (may contain spaces, e.g. `Bip01 L Thigh`).
    pub name: String,
    /// Index of the parent in [`Bvh::joints`]; `None` for the root.
    pub parent: Option<usize>,
    /// Depth below the root (the root is 0).
    pub depth: usize,
    /// Translation from the parent at rest, file units.
    pub offset: DVec3,
    /// The joint's channels in the order listed (the order its values appear in a frame).
    pub channels: Vec<Channel>,
    /// Index of the first of this joint's channels in a frame's values.
    pub first_channel: usize,
    /// The first `End Site`'s offset, if the joint has one.
    pub end_site: Option<DVec3>,
    /// Line of the `ROOT`/`JOINT` keyword.
    pub line: u32,
}

/// A parsed BVH file.
#[derive(Debug, Clone, PartialEq)]
pub struct Bvh {
    /// Every joint, parents before children (file order).
    pub joints: Vec<BvhJoint>,
    /// Seconds between frames (`Frame Time`).
    pub frame_time_s: f64,
    /// Channels per frame (the sum over the joints).
    pub channel_count: usize,
    /// `frames × channel_count` values, frame-major, as written (degrees, file units).
    pub values: Vec<f64>,
}

/// What is wrong with a BVH file, and where.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("line {line}: {kind}")]
pub struct BvhError {
    /// 1-based line number.
    pub line: u32,
    /// What is wrong.
    pub kind: BvhErrorKind,
}

/// The ways a BVH file can be malformed ([`BvhError::kind`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BvhErrorKind {
    /// Said without quoting the file: it may be any file at all.
    #[error("not a BVH file (it does not start with HIERARCHY)")]
    NotBvh,
    #[error("expected {expected}, found {found}")]
    /// A keyword or value other than the one the grammar needs here.
    Expected {
        /// What the grammar needs, e.g. `CHANNELS n …`.
        expected: &'static str,
        /// The word found instead, quoted (clipped to 40 bytes).
        found: String,
    },
    #[error("the file ends inside {0}")]
    /// The file ends before a construct is complete; the construct it ends inside.
    UnexpectedEnd(&'static str),
    #[error("`{0}` is not a number")]
    /// A word that should be a finite number is not (the word, clipped to 40 bytes).
    Number(String),
    #[error("{what} {value} must be {range}")]
    /// A number outside the range it must lie in.
    OutOfRange {
        /// What the number is, e.g. `Frame Time`.
        what: &'static str,
        /// The number as read.
        value: f64,
        /// The allowed range, in words (e.g. `in (0, 1] s`).
        range: &'static str,
    },
    #[error(
        "unknown channel `{0}` (known: Xposition, Yposition, Zposition, Xrotation, Yrotation, Zrotation)"
    )]
    /// A channel name other than the six BVH knows (the name as written).
    UnknownChannel(String),
    #[error("channel {channel:?} is listed twice")]
    /// A joint lists the same channel twice.
    DuplicateChannel {
        /// The repeated channel.
        channel: Channel,
    },
    #[error("CHANNELS says {declared} but lists {listed}")]
    /// A `CHANNELS` line's count differs from the channels it lists.
    ChannelCount {
        /// The count given after `CHANNELS`.
        declared: usize,
        /// How many channel names follow it.
        listed: usize,
    },
    #[error("joint `{0}` has no name")]
    /// A `ROOT` or `JOINT` keyword (the one given) without a name after it.
    MissingName(&'static str),
    #[error("a second ROOT; flinch reads one skeleton per file")]
    /// The file has more than one `ROOT`.
    SecondRoot,
    #[error("frame {frame} has {found} values; the hierarchy has {expected} channels")]
    /// A frame line has a different number of values than the hierarchy has channels.
    FrameValues {
        /// The frame's index, 0-based.
        frame: usize,
        /// Values on the line.
        found: usize,
        /// Channels in the hierarchy.
        expected: usize,
    },
    #[error("the file ends after {found} of the {declared} frames it declares")]
    /// The file ends before the declared number of frames.
    MissingFrames {
        /// Frames present.
        found: usize,
        /// Frames the `Frames:` line declares.
        declared: usize,
    },
    #[error("more frames than the {declared} declared")]
    /// More frame lines follow than the `Frames:` line declares.
    ExtraFrames {
        /// Frames the `Frames:` line declares.
        declared: usize,
    },
    #[error("no frames: a clip needs at least one")]
    /// The file declares zero frames.
    NoFrames,
    #[error("joint `{name}` is defined twice (first on line {first})")]
    /// Two joints have the same name.
    DuplicateJoint {
        /// The name (clipped to 40 bytes).
        name: String,
        /// Line of the first joint with that name.
        first: u32,
    },
    #[error("more than {MAX_JOINTS} joints")]
    /// The hierarchy has more than `MAX_JOINTS` (1024) joints.
    TooManyJoints,
}

/// The most joints a file may have: far above any motion-capture rig (CMU's has 31, a full
/// hand-and-face rig a few hundred).
pub(crate) const MAX_JOINTS: usize = 1024;

/// The longest frame time read, seconds.
pub(crate) const MAX_FRAME_TIME_S: f64 = 1.0;

/// At most this many channels on one joint (3 positions and 3 rotations).
const MAX_CHANNELS: usize = 6;

/// Lines of the text with their 1-based numbers, blank lines skipped.
struct Lines<'a> {
    inner: std::iter::Enumerate<std::str::Lines<'a>>,
    last: u32,
}

impl<'a> Lines<'a> {
    fn next(&mut self) -> Option<(u32, &'a str)> {
        for (i, l) in self.inner.by_ref() {
            let n = u32::try_from(i + 1).unwrap_or(u32::MAX);
            self.last = n;
            let l = l.trim();
            if !l.is_empty() {
                return Some((n, l));
            }
        }
        None
    }

    fn expect(&mut self, inside: &'static str) -> Result<(u32, &'a str), BvhError> {
        let last = self.last;
        self.next().ok_or(BvhError { line: last.max(1), kind: BvhErrorKind::UnexpectedEnd(inside) })
    }
}

fn err(line: u32, kind: BvhErrorKind) -> BvhError {
    BvhError { line, kind }
}

fn number(line: u32, word: &str) -> Result<f64, BvhError> {
    match word.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(err(line, BvhErrorKind::Number(clip(word)))),
    }
}

fn expected(line: u32, expected: &'static str, found: &str) -> BvhError {
    err(line, BvhErrorKind::Expected { expected, found: format!("`{}`", clip(found)) })
}

/// At most 40 bytes of a word for a message (a line may be megabytes long).
fn clip(word: &str) -> String {
    if word.len() > 40 { format!("{}…", truncate(word, 40)) } else { word.to_owned() }
}

fn truncate(s: &str, max: usize) -> &str {
    let end = (0..=max.min(s.len())).rev().find(|&i| s.is_char_boundary(i)).unwrap_or(0);
    &s[..end]
}

impl Bvh {
    /// Parses a whole file.
    pub fn parse(text: &str) -> Result<Bvh, BvhError> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text); // a UTF-8 byte-order mark
        let mut lines = Lines { inner: text.lines().enumerate(), last: 1 };
        let (n, l) = lines.expect("the file (no HIERARCHY)")?;
        if !l.eq_ignore_ascii_case("HIERARCHY") {
            return Err(err(n, BvhErrorKind::NotBvh));
        }
        let (joints, channel_count, motion_line) = parse_hierarchy(&mut lines)?;
        let (frames, frame_time_s) = parse_motion_header(&mut lines, motion_line)?;
        // Never trust the declared count for allocation: a malformed header must not abort.
        let mut values = Vec::with_capacity(frames.saturating_mul(channel_count).min(text.len() / 2 + 1));
        let mut found = 0;
        while let Some((n, l)) = lines.next() {
            if found == frames {
                return Err(err(n, BvhErrorKind::ExtraFrames { declared: frames }));
            }
            let before = values.len();
            for word in l.split_whitespace() {
                values.push(number(n, word)?);
            }
            let count = values.len() - before;
            if count != channel_count {
                return Err(err(
                    n,
                    BvhErrorKind::FrameValues { frame: found, found: count, expected: channel_count },
                ));
            }
            found += 1;
        }
        if found < frames {
            return Err(err(lines.last, BvhErrorKind::MissingFrames { found, declared: frames }));
        }
        Ok(Bvh { joints, frame_time_s, channel_count, values })
    }

    /// Number of frames.
    #[must_use]
    pub fn frame_count(&self) -> usize {
        self.values.len().checked_div(self.channel_count).unwrap_or(0)
    }

    /// One frame's channel values.
    #[must_use]
    pub fn frame(&self, f: usize) -> &[f64] {
        &self.values[f * self.channel_count..(f + 1) * self.channel_count]
    }

    /// The joint named exactly `name`.
    #[must_use]
    pub(crate) fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// True when `ancestor` is `joint` or above it.
    #[must_use]
    pub(crate) fn is_ancestor(&self, ancestor: usize, joint: usize) -> bool {
        let mut j = Some(joint);
        while let Some(k) = j {
            if k == ancestor {
                return true;
            }
            j = self.joints[k].parent;
        }
        false
    }

    /// World positions of the joints at rest (every rotation zero), file units.
    #[must_use]
    pub(crate) fn rest_positions(&self) -> Vec<DVec3> {
        let mut p = vec![DVec3::ZERO; self.joints.len()];
        for (i, j) in self.joints.iter().enumerate() {
            p[i] = j.parent.map_or(DVec3::ZERO, |q| p[q]) + j.offset;
        }
        p
    }

    /// A joint's local translation and rotation in frame `f`.
    #[must_use]
    pub(crate) fn local(&self, f: usize, joint: usize) -> (DVec3, DQuat) {
        let j = &self.joints[joint];
        let values = &self.frame(f)[j.first_channel..j.first_channel + j.channels.len()];
        let mut t = j.offset;
        let mut position = DVec3::ZERO;
        let mut has_position = false;
        let mut q = DQuat::IDENTITY;
        for (&c, &v) in j.channels.iter().zip(values) {
            if c.is_rotation() {
                q *= DQuat::from_axis_angle(c.axis(), v.to_radians());
            } else {
                position += c.axis() * v;
                has_position = true;
            }
        }
        if has_position {
            // Each position channel replaces its own component of the offset.
            for c in &j.channels {
                match c {
                    Channel::Xposition => t.x = position.x,
                    Channel::Yposition => t.y = position.y,
                    Channel::Zposition => t.z = position.z,
                    _ => {}
                }
            }
        }
        (t, q.normalize())
    }

    /// World positions and orientations of every joint in frame `f` (file units), into the
    /// given buffers (one entry per joint).
    pub(crate) fn world(&self, f: usize, positions: &mut [DVec3], orientations: &mut [DQuat]) {
        for (i, j) in self.joints.iter().enumerate() {
            let (t, q) = self.local(f, i);
            match j.parent {
                None => {
                    positions[i] = t;
                    orientations[i] = q;
                }
                Some(p) => {
                    positions[i] = positions[p] + orientations[p] * t;
                    orientations[i] = orientations[p] * q;
                }
            }
        }
    }
}

/// `ROOT … }` up to `MOTION`: the joints, the channel count and the `MOTION` line.
fn parse_hierarchy<'a>(lines: &mut Lines<'a>) -> Result<(Vec<BvhJoint>, usize, u32), BvhError> {
    let mut joints: Vec<BvhJoint> = Vec::new();
    // Name → line, so the duplicate check is not a scan of every joint so far.
    let mut lines_by_name: HashMap<&str, u32> = HashMap::new();
    let mut channel_count = 0;
    // Open blocks: Some(joint index) for a joint, None for an End Site.
    let mut stack: Vec<Option<usize>> = Vec::new();
    // What the next lines must be: after ROOT/JOINT/End Site, `{` then OFFSET (then CHANNELS).
    #[derive(PartialEq)]
    enum Want {
        Root,
        Brace,
        Offset,
        Channels,
        Body,
    }
    let mut want = Want::Root;
    loop {
        let inside = if stack.is_empty() { "the hierarchy" } else { "a joint's braces" };
        let (n, l) = lines.expect(inside)?;
        let (word, rest) = l.split_once(char::is_whitespace).map_or((l, ""), |(w, r)| (w, r.trim()));
        match want {
            Want::Brace => {
                if l != "{" {
                    return Err(expected(n, "`{`", l));
                }
                want = Want::Offset;
                continue;
            }
            Want::Offset => {
                if !word.eq_ignore_ascii_case("OFFSET") {
                    return Err(expected(n, "OFFSET x y z", l));
                }
                let v: Vec<&str> = rest.split_whitespace().collect();
                if v.len() != 3 {
                    return Err(expected(n, "three numbers after OFFSET", l));
                }
                let offset = DVec3::new(number(n, v[0])?, number(n, v[1])?, number(n, v[2])?);
                match stack.last() {
                    Some(Some(j)) => {
                        joints[*j].offset = offset;
                        want = Want::Channels;
                    }
                    _ => {
                        // An End Site: recorded on its joint (the first one only).
                        let owner = stack.iter().rev().find_map(|s| *s);
                        if let Some(j) = owner {
                            joints[j].end_site.get_or_insert(offset);
                        }
                        want = Want::Body;
                    }
                }
                continue;
            }
            Want::Channels => {
                if !word.eq_ignore_ascii_case("CHANNELS") {
                    return Err(expected(n, "CHANNELS n …", l));
                }
                let mut words = rest.split_whitespace();
                let declared_word = words.next().unwrap_or("");
                let declared = declared_word
                    .parse::<usize>()
                    .map_err(|_| expected(n, "the number of channels", declared_word))?;
                if declared > MAX_CHANNELS {
                    return Err(err(
                        n,
                        BvhErrorKind::OutOfRange {
                            what: "the channel count",
                            value: declared as f64,
                            range: "at most 6",
                        },
                    ));
                }
                let mut channels = Vec::with_capacity(declared);
                for w in words {
                    let c = Channel::parse(w).ok_or_else(|| err(n, BvhErrorKind::UnknownChannel(clip(w))))?;
                    if channels.contains(&c) {
                        return Err(err(n, BvhErrorKind::DuplicateChannel { channel: c }));
                    }
                    if channels.len() == MAX_CHANNELS {
                        return Err(err(
                            n,
                            BvhErrorKind::ChannelCount { declared, listed: MAX_CHANNELS + 1 },
                        ));
                    }
                    channels.push(c);
                }
                if channels.len() != declared {
                    return Err(err(n, BvhErrorKind::ChannelCount { declared, listed: channels.len() }));
                }
                if let Some(Some(j)) = stack.last() {
                    joints[*j].first_channel = channel_count;
                    channel_count += channels.len();
                    joints[*j].channels = channels;
                }
                want = Want::Body;
                continue;
            }
            Want::Root | Want::Body => {}
        }
        let keyword = word.to_ascii_uppercase();
        match keyword.as_str() {
            "ROOT" | "JOINT" => {
                let is_root = keyword == "ROOT";
                if is_root != (want == Want::Root) {
                    if is_root {
                        return Err(err(n, BvhErrorKind::SecondRoot));
                    }
                    return Err(expected(n, "ROOT", l));
                }
                if matches!(stack.last(), Some(None)) {
                    return Err(expected(n, "`}` closing the End Site", l));
                }
                let name = rest.trim_end_matches('{').trim();
                if name.is_empty() {
                    return Err(err(n, BvhErrorKind::MissingName(if is_root { "ROOT" } else { "JOINT" })));
                }
                if joints.len() == MAX_JOINTS {
                    return Err(err(n, BvhErrorKind::TooManyJoints));
                }
                if let Some(&first) = lines_by_name.get(name) {
                    return Err(err(n, BvhErrorKind::DuplicateJoint { name: clip(name), first }));
                }
                lines_by_name.insert(name, n);
                let parent = stack.last().copied().flatten();
                joints.push(BvhJoint {
                    name: name.to_owned(),
                    parent,
                    depth: stack.len(),
                    offset: DVec3::ZERO,
                    channels: Vec::new(),
                    first_channel: channel_count,
                    end_site: None,
                    line: n,
                });
                stack.push(Some(joints.len() - 1));
                want = if rest.ends_with('{') { Want::Offset } else { Want::Brace };
            }
            "END" => {
                if stack.is_empty() || !rest.to_ascii_lowercase().starts_with("site") {
                    return Err(expected(n, "a joint", l));
                }
                if matches!(stack.last(), Some(None)) {
                    return Err(expected(n, "`}` closing the End Site", l));
                }
                stack.push(None);
                want = if rest.ends_with('{') { Want::Offset } else { Want::Brace };
            }
            "}" => {
                if stack.pop().is_none() {
                    return Err(expected(n, "ROOT", l));
                }
                if stack.is_empty() {
                    want = Want::Root;
                }
            }
            "MOTION" if stack.is_empty() && !joints.is_empty() => {
                return Ok((joints, channel_count, n));
            }
            _ => {
                let what = if stack.is_empty() {
                    if joints.is_empty() { "ROOT" } else { "MOTION" }
                } else {
                    "JOINT, End Site or `}`"
                };
                return Err(expected(n, what, l));
            }
        }
    }
}

/// `Frames: N` and `Frame Time: t` after `MOTION`.
fn parse_motion_header(lines: &mut Lines<'_>, motion_line: u32) -> Result<(usize, f64), BvhError> {
    let _ = motion_line;
    let (n, l) = lines.expect("the MOTION header")?;
    let count = l
        .strip_prefix("Frames:")
        .or_else(|| l.strip_prefix("FRAMES:"))
        .ok_or_else(|| expected(n, "Frames: N", l))?
        .trim();
    let frames: usize = count.parse().map_err(|_| expected(n, "a whole number of frames", count))?;
    if frames == 0 {
        return Err(err(n, BvhErrorKind::NoFrames));
    }
    let (n, l) = lines.expect("the MOTION header")?;
    let time = l
        .strip_prefix("Frame Time:")
        .or_else(|| l.strip_prefix("FRAME TIME:"))
        .ok_or_else(|| expected(n, "Frame Time: seconds", l))?
        .trim();
    let frame_time_s = number(n, time)?;
    // Real clips run at 24–240 frames per second; a frame a second is already a slide show.
    if !(frame_time_s > 0.0 && frame_time_s <= MAX_FRAME_TIME_S) {
        return Err(err(
            n,
            BvhErrorKind::OutOfRange { what: "Frame Time", value: frame_time_s, range: "in (0, 1] s" },
        ));
    }
    Ok((frames, frame_time_s))
}

impl fmt::Display for Channel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self, f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: &str = "HIERARCHY
ROOT Hips
{
  OFFSET 0 1 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Bip01 L Thigh
  {
    OFFSET 0.1 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 -0.4 0
    }
  }
}
MOTION
Frames: 2
Frame Time: .5
0 1 0 0 0 0 0 0 0
0.5 1 0 90 0 0 0 90 0
";

    #[test]
    fn parses_names_with_spaces_channels_and_frames() {
        let b = Bvh::parse(SMALL).unwrap();
        assert_eq!(b.joints.len(), 2);
        assert_eq!(b.joints[1].name, "Bip01 L Thigh");
        assert_eq!(b.joints[1].parent, Some(0));
        assert_eq!(b.joints[1].depth, 1);
        assert_eq!(b.joints[1].first_channel, 6);
        assert_eq!(b.joints[1].end_site, Some(DVec3::new(0.0, -0.4, 0.0)));
        assert_eq!(b.joints[1].line, 6);
        assert_eq!(b.channel_count, 9);
        assert_eq!(b.frame_count(), 2);
        assert_eq!(b.frame_time_s, 0.5);
        assert_eq!(b.frame(1)[0], 0.5);
    }

    #[test]
    fn rotation_channels_multiply_in_the_listed_order() {
        let b = Bvh::parse(SMALL).unwrap();
        // Root: Zrotation 90 → the thigh's offset (+X) turns to +Y.
        let mut p = vec![DVec3::ZERO; 2];
        let mut q = vec![DQuat::IDENTITY; 2];
        b.world(1, &mut p, &mut q);
        assert!((p[0] - DVec3::new(0.5, 1.0, 0.0)).length() < 1e-12, "position channels replace the offset");
        assert!((p[1] - DVec3::new(0.5, 1.1, 0.0)).length() < 1e-12, "{}", p[1]);
        // Thigh: Zrotation 0, Xrotation 90 (listed second), Yrotation 0 → local R_x(90°).
        let (_, local) = b.local(1, 1);
        assert!(local.angle_between(DQuat::from_rotation_x(90f64.to_radians())) < 1e-12);
        // Order matters: Rz(a)·Rx(b) is not Rx(b)·Rz(a).
        let text = SMALL.replace("0.5 1 0 90 0 0 0 90 0", "0 0 0 0 0 0 30 40 0");
        let b = Bvh::parse(&text).unwrap();
        let (_, local) = b.local(1, 1);
        let zx = DQuat::from_rotation_z(30f64.to_radians()) * DQuat::from_rotation_x(40f64.to_radians());
        assert!(local.angle_between(zx) < 1e-12);
    }

    fn error_of(text: &str) -> BvhError {
        Bvh::parse(text).expect_err("malformed input must be an error")
    }

    #[test]
    fn malformed_files_are_errors_with_their_line() {
        let cases: [(&str, u32, &str); 14] = [
            ("", 1, "ends inside the file"),
            ("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 x 0\n", 4, "`x` is not a number"),
            ("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n", 4, "three numbers"),
            ("HIERARCHY\nROOT\n{\n", 2, "has no name"),
            ("HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 99999999999 Xrotation\n", 5, "at most 6"),
            ("HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 2 Xrotation\n", 5, "says 2 but lists 1"),
            (
                "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 2 Xrotation Wrotation\n",
                5,
                "unknown channel `Wrotation`",
            ),
            ("HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 2 Xrotation Xrotation\n", 5, "listed twice"),
            (
                "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n}\nMOTION\nFrames: 2\nFrame Time: 0.1\n1\n",
                10,
                "after 1 of the 2",
            ),
            (
                "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n1 2\n",
                10,
                "has 2 values",
            ),
            (
                "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n}\nMOTION\nFrames: 1\nFrame Time: -1\n1\n",
                9,
                "Frame Time -1",
            ),
            (
                "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\nnan\n",
                10,
                "`nan` is not",
            ),
            (
                "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n1\n2\n",
                11,
                "more frames",
            ),
            ("HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\nJOINT A\n{\n", 6, "defined twice"),
        ];
        for (text, line, message) in cases {
            let e = error_of(text);
            assert_eq!(e.line, line, "{text:?}: {e}");
            assert!(e.to_string().contains(message), "{text:?}: {e}");
        }
    }

    #[test]
    fn the_frame_time_is_at_most_a_second() {
        let with = |t: &str| SMALL.replace("Frame Time: .5", &format!("Frame Time: {t}"));
        assert_eq!(Bvh::parse(&with("1")).unwrap().frame_time_s, 1.0);
        for t in ["2", "1.0001", "1e300", "0", "-0.1"] {
            let e = error_of(&with(t));
            assert_eq!(e.line, 18, "{t}: {e}");
            assert!(e.to_string().contains(" must be in (0, 1] s"), "{t}: {e}");
        }
        assert_eq!(error_of(&with("2")).to_string(), "line 18: Frame Time 2 must be in (0, 1] s");
    }

    /// A valid file of `joints` joints, every one a child of the root (flat) or of the one
    /// before (a chain), with one frame.
    fn generated(joints: usize, chain: bool) -> String {
        use std::fmt::Write as _;
        let mut s = String::from("HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n");
        for i in 1..joints {
            let _ = write!(s, "JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 1 Xrotation\n");
            if !chain {
                s.push_str("}\n");
            }
        }
        for _ in 0..if chain { joints } else { 1 } {
            s.push_str("}\n");
        }
        s.push_str("MOTION\nFrames: 1\nFrame Time: 0.1\n");
        s.push_str(&"0 ".repeat(joints));
        s.push('\n');
        s
    }

    #[test]
    fn a_hierarchy_of_200000_joints_is_refused_quickly() {
        // The JOINT line of joint `MAX_JOINTS` (the root is joint 0, on line 2).
        for (chain, line) in [(false, 6 + 5 * (MAX_JOINTS - 1)), (true, 6 + 4 * (MAX_JOINTS - 1))] {
            let text = generated(200_000, chain);
            let start = std::time::Instant::now();
            let result = Bvh::parse(&text);
            let took = start.elapsed();
            // Milliseconds now; the quadratic name check took 290 s (debug build) on the flat one.
            assert!(took < std::time::Duration::from_secs(3), "chain {chain}: {took:?}");
            let Err(e) = result else { panic!("chain {chain}: 200,000 joints were accepted") };
            assert_eq!(e.to_string(), format!("line {line}: more than {MAX_JOINTS} joints"), "chain {chain}");
        }
        let at_limit = Bvh::parse(&generated(MAX_JOINTS, true)).unwrap();
        assert_eq!(at_limit.joints.len(), MAX_JOINTS);
    }

    #[test]
    fn truncated_and_garbled_files_never_panic() {
        // Every prefix of a small file, and every byte replaced by a few kinds of junk.
        for end in 0..SMALL.len() {
            let _ = Bvh::parse(&SMALL[..end]);
        }
        let bytes = SMALL.as_bytes();
        for i in 0..bytes.len() {
            for junk in [b'{', b'}', b'x', b'\n', b' ', b'-', b'9'] {
                let mut b = bytes.to_vec();
                b[i] = junk;
                let text = String::from_utf8_lossy(&b);
                if let Err(e) = Bvh::parse(&text) {
                    assert!(e.line >= 1 && e.line as usize <= text.lines().count().max(1), "{e}");
                }
            }
        }
        // A huge declared frame count does not allocate for it.
        let text = SMALL.replace("Frames: 2", "Frames: 999999999999999");
        assert!(matches!(error_of(&text).kind, BvhErrorKind::MissingFrames { found: 2, .. }));
    }
}
