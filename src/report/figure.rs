//! A figure of the report: its SVG as drawn (text as text, in the embedded font's family), and
//! where it goes.

/// Which part of the report a figure belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum Section {
    Filmstrips,
    Idle,
    Joints,
    Hazards,
    Timing,
    Faults,
}

impl Section {
    pub(crate) fn title(self) -> &'static str {
        match self {
            Section::Filmstrips => "Reflexes",
            Section::Idle => "Idle behaviours",
            Section::Joints => "Joint angles",
            Section::Hazards => "Hazard distance",
            Section::Timing => "Loop timing",
            Section::Faults => "Faults",
        }
    }
}

/// One figure.
#[derive(Debug, Clone)]
pub(crate) struct Figure {
    /// File stem of its PNG (`reflex-1`, `joints-r_arm`, …).
    pub(crate) stem: String,
    /// Its heading in the HTML.
    pub(crate) title: String,
    /// What it shows, a sentence or two under it.
    pub(crate) caption: String,
    pub(crate) section: Section,
    /// The SVG as drawn.
    pub(crate) svg: String,
    /// A filmstrip's panels (empty for charts).
    pub(crate) panels: Vec<super::PanelLayout>,
}
