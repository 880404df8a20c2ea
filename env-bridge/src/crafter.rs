//! Crafter through an embedded CPython (pyo3): each frame is copied by the buffer protocol
//! straight from Crafter's numpy array into the caller's slice (a loaned shared-memory sample).

use std::ffi::CString;

use coi_protocol::payload::{FRAME_BYTES, SEMANTIC_SIZE, WorldState};
use pyo3::buffer::PyBuffer;
use pyo3::exceptions::PyModuleNotFoundError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyModule};

use crate::python_env::{PythonEnv, SETUP_COMMAND};
use crate::rules::Rules;

const MODULE_SOURCE: &str = include_str!("../python/coi_crafter.py");
/// What coi_crafter.py imports for large worlds (see the file).
const LARGE_WORLD_SOURCE: &str = include_str!("../python/coi_large_world.py");

/// Why Crafter could not be started or stepped.
#[derive(Debug, thiserror::Error)]
pub enum CrafterError {
    /// Crafter (or numpy) is not importable, or no venv was found.
    #[error(
        "Crafter is not installed in the Python environment: {detail}. Run {SETUP_COMMAND} to install it"
    )]
    Missing {
        /// What was missing.
        detail: String,
    },
    /// Python raised an exception.
    #[error("Crafter raised: {0}")]
    Python(String),
}

impl CrafterError {
    fn from_py(py: Python<'_>, e: PyErr) -> Self {
        if e.is_instance_of::<PyModuleNotFoundError>(py) {
            CrafterError::Missing {
                detail: e.to_string(),
            }
        } else {
            CrafterError::Python(e.to_string())
        }
    }
}

/// What a step did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepOutcome {
    /// The episode is over (death or length reached).
    pub done: bool,
    /// The player died.
    pub dead: bool,
}

/// One Crafter world with coi's rules (see `python/coi_crafter.py`).
#[derive(Debug)]
pub struct Crafter {
    bridge: Py<PyAny>,
    world_size: (u32, u32),
}

impl Crafter {
    /// Starts the interpreter on `python`'s venv and builds a world with `rules`.
    pub fn open(python: &PythonEnv, rules: &Rules) -> Result<Self, CrafterError> {
        Python::attach(|py| {
            Self::open_in(py, python, rules).map_err(|e| CrafterError::from_py(py, e))
        })
    }

    fn open_in(py: Python<'_>, python: &PythonEnv, rules: &Rules) -> PyResult<Self> {
        let activate = CString::new(python.activation_code())?;
        py.run(&activate, None, None)?;
        // Made first, so that coi_crafter's `import coi_large_world` finds it in sys.modules.
        let large = CString::new(LARGE_WORLD_SOURCE)?;
        PyModule::from_code(py, &large, c"coi_large_world.py", c"coi_large_world")?;
        let source = CString::new(MODULE_SOURCE)?;
        let module = PyModule::from_code(py, &source, c"coi_crafter.py", c"coi_crafter")?;
        let start_inventory = PyDict::new(py);
        for (item, count) in &rules.start_inventory {
            start_inventory.set_item(item, *count)?;
        }
        let bridge = module.getattr("Bridge")?.call1((
            (rules.world_size[0], rules.world_size[1]),
            rules.episode_length,
            rules.peaceful,
            rules.survival_loss,
            rules.constant_daylight,
            start_inventory,
        ))?;
        let (w, h): (u32, u32) = bridge.call_method0("world_size")?.extract()?;
        Ok(Self {
            bridge: bridge.unbind(),
            world_size: (w, h),
        })
    }

    /// Generates the world of `seed` (the first world of `crafter.Env(seed=seed)`), writing
    /// the first frame and state.
    pub fn reset(
        &self,
        seed: u64,
        pixels: &mut [u8; FRAME_BYTES],
        state: &mut WorldState,
    ) -> Result<(), CrafterError> {
        Python::attach(|py| {
            let mut run = || -> PyResult<()> {
                let obs = self.bridge.bind(py).call_method1("reset", (seed,))?;
                copy_into(py, &obs, pixels)?;
                self.fill_state(py, state)
            };
            run().map_err(|e| CrafterError::from_py(py, e))
        })
    }

    /// Applies `action` (0..17), writing the next frame and state.
    pub fn step(
        &self,
        action: u8,
        pixels: &mut [u8; FRAME_BYTES],
        state: &mut WorldState,
    ) -> Result<StepOutcome, CrafterError> {
        Python::attach(|py| {
            let mut run = || -> PyResult<StepOutcome> {
                let result = self.bridge.bind(py).call_method1("step", (action,))?;
                let (obs, done, dead): (Bound<'_, PyAny>, bool, bool) = result.extract()?;
                copy_into(py, &obs, pixels)?;
                self.fill_state(py, state)?;
                Ok(StepOutcome { done, dead })
            };
            run().map_err(|e| CrafterError::from_py(py, e))
        })
    }

    fn fill_state(&self, py: Python<'_>, state: &mut WorldState) -> PyResult<()> {
        let tuple = self.bridge.bind(py).call_method0("state")?;
        type Raw<'py> = (
            i32,
            i32,
            i8,
            i8,
            u8,
            f32,
            Bound<'py, PyAny>,
            Bound<'py, PyAny>,
            Bound<'py, PyAny>,
        );
        let (px, py_, fx, fy, sleeping, daylight, inventory, achievements, semantic): Raw<'_> =
            tuple.extract()?;
        state.player_x = px;
        state.player_y = py_;
        state.facing_x = fx;
        state.facing_y = fy;
        state.sleeping = sleeping;
        state.daylight = daylight;
        state.world_width = self.world_size.0;
        state.world_height = self.world_size.1;
        copy_into(py, &inventory, &mut state.inventory)?;
        copy_into(py, &achievements, &mut state.achievements)?;
        copy_into(
            py,
            &semantic,
            &mut state.semantic[..SEMANTIC_SIZE * SEMANTIC_SIZE],
        )?;
        Ok(())
    }

    /// An independent copy of the world as it is now (for the oracle): stepping it leaves
    /// this one untouched.
    pub fn fork(&self) -> Result<Self, CrafterError> {
        Python::attach(|py| {
            let bridge = self
                .bridge
                .bind(py)
                .call_method0("fork")
                .map_err(|e| CrafterError::from_py(py, e))?;
            Ok(Self {
                bridge: bridge.unbind(),
                world_size: self.world_size,
            })
        })
    }

    /// World size in tiles.
    pub fn world_size(&self) -> (u32, u32) {
        self.world_size
    }
}

/// Copies a numpy array (any strides) in C order into `out`, which must match its size.
fn copy_into<T: pyo3::buffer::Element + Copy>(
    py: Python<'_>,
    array: &Bound<'_, PyAny>,
    out: &mut [T],
) -> PyResult<()> {
    let buffer = PyBuffer::<T>::get(array)?;
    buffer.copy_to_slice(py, out)
}
