//! The H-Anim humanoid: joint names and aliases, the LOA-1 body, model-file loaders, poses and
//! forward kinematics.

mod body;
mod geometry;
mod humanoid;
pub mod loa1;
pub mod model;
pub mod names;
mod names_table;
mod transform;
pub mod vrml;
pub mod x3d;

pub use body::{Body, BodyError, Frames, Pose};
pub use humanoid::{SegmentGeometry, Skeleton, SkeletonJoint, SkeletonSource};
pub use loa1::{JOINT_COUNT, Joint, Limb, LimbPart, LimbSet, Segment};
pub use model::{ModelError, ModelFile, ModelFileError, ModelFormat, ModelJoint, ModelSegment, SourcePos};
