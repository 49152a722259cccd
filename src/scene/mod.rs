//! The spec every stage of a scene takes ([`SceneSpec`]): the model, the groups that are not
//! contact, the instruments and the step settings. Built in code ([`crate::scenes`]), from a
//! scenario source ([`crate::scenario`]) or read from a package ([`crate::package`]).

mod check;
mod warnings;

pub use check::{MAX_SCENE_MULTIPLE, QUATERNION_NORM_TOL, SpecError};
pub use warnings::{
    Components, MOST_NODES_FRACTION, PLAUSIBLE_SIZE_M, REACH_HORIZON_S, SceneWarning, components, components_of,
    scene_warnings,
};

use crate::constraints::{ConstraintGroup, GroupNodeError};
use crate::contact::Instrument;
use crate::model::{Model, ModelError};
use crate::step::{StepError, StepSettings};

/// Why a scene could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The model (mesh or materials) is invalid.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The boundary conditions are invalid.
    #[error(transparent)]
    Step(#[from] StepError),
    /// A value of the scene is out of range ([`SceneSpec::check`]).
    #[error("scene '{name}': {source}")]
    Value {
        /// The scene.
        name: String,
        /// What is wrong.
        source: SpecError,
    },
}

impl From<GroupNodeError> for SceneError {
    fn from(e: GroupNodeError) -> Self {
        SceneError::Step(e.into())
    }
}

/// Everything a scene needs before it runs: model, fixed groups, instruments, settings.
#[derive(Clone, Debug)]
pub struct SceneSpec {
    /// Scene name.
    pub name: String,
    /// The model.
    pub model: Model,
    /// Groups that are not contact (a fixed base).
    pub groups: Vec<ConstraintGroup>,
    /// Instruments (empty: no contact stage).
    pub instruments: Vec<Instrument>,
    /// Settings.
    pub settings: StepSettings,
    /// The tissue's surface nodes, where contact is tested, when already known (a package
    /// stores them); `None`: the contact stage finds them from the mesh.
    pub surface_nodes: Option<Vec<u32>>,
}

impl SceneSpec {
    /// Whether any region can fracture (the fracture stage exists only then).
    pub fn has_fracture(&self) -> bool {
        self.model.can_fracture()
    }

    /// What is probably a mistake in the scene ([`scene_warnings`]: the editor, `compile`,
    /// `validate` and `run` show the same list).
    pub fn warnings(&self) -> Vec<SceneWarning> {
        scene_warnings(&self.model.mesh, &self.groups, &self.instruments)
    }

    /// Whether the scene has instruments (the contact stage exists only then).
    pub fn has_contact(&self) -> bool {
        !self.instruments.is_empty()
    }
}
