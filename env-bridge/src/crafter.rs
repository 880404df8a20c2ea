//! Crafter through an embedded CPython (pyo3): each frame is copied by the buffer protocol
//! straight from Crafter's numpy array into the caller's slice (a loaned shared-memory sample).

use std::ffi::CString;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use coi_protocol::payload::{FRAME_BYTES, SEMANTIC_SIZE, WorldState};
use pyo3::buffer::PyBuffer;
use pyo3::exceptions::PyModuleNotFoundError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyModule};

use crate::render::{GRID, ITEMS, RenderError, Renderer, Texture, View};
use coi_protocol::config::Render;
use coi_protocol::{PythonEnv, SETUP_COMMAND};
use coi_world::Rules;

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
    /// The Rust renderer refused Crafter's textures or a view.
    #[error("rendering in Rust: {0}")]
    Render(#[from] RenderError),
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
    /// `None`: Crafter renders.
    renderer: Option<Arc<Renderer>>,
    /// Time spent in the Rust renderer so far, in nanoseconds.
    render_ns: AtomicU64,
}

impl Crafter {
    /// Starts the interpreter on `python`'s venv and builds a world with `rules`, its frames
    /// drawn in Rust.
    pub fn open(python: &PythonEnv, rules: &Rules) -> Result<Self, CrafterError> {
        Self::open_with(python, rules, Render::default())
    }

    /// As [`Crafter::open`], with the frame drawn by `render`.
    pub fn open_with(
        python: &PythonEnv,
        rules: &Rules,
        render: Render,
    ) -> Result<Self, CrafterError> {
        Python::attach(|py| {
            let bridge = Self::open_in(py, python, rules, render)
                .map_err(|e| CrafterError::from_py(py, e))?;
            let renderer = match render {
                Render::Rust => Some(Arc::new(load_renderer(bridge.bridge.bind(py))?)),
                Render::Crafter => None,
            };
            Ok(Self { renderer, ..bridge })
        })
    }

    /// Who draws this world's frames.
    pub fn render(&self) -> Render {
        match self.renderer {
            Some(_) => Render::Rust,
            None => Render::Crafter,
        }
    }

    fn open_in(
        py: Python<'_>,
        python: &PythonEnv,
        rules: &Rules,
        render: Render,
    ) -> PyResult<Self> {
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
            render == Render::Rust,
        ))?;
        let (w, h): (u32, u32) = bridge.call_method0("world_size")?.extract()?;
        Ok(Self {
            bridge: bridge.unbind(),
            world_size: (w, h),
            renderer: None,
            render_ns: AtomicU64::new(0),
        })
    }

    /// The frame Python returned (Crafter's array, or the view Rust renders) into `pixels`.
    fn frame_into(
        &self,
        py: Python<'_>,
        obs: &Bound<'_, PyAny>,
        inventory: &[u8; ITEMS],
        pixels: &mut [u8; FRAME_BYTES],
    ) -> Result<(), CrafterError> {
        let Some(renderer) = &self.renderer else {
            return copy_into(py, obs, pixels).map_err(|e| CrafterError::from_py(py, e));
        };
        let grab = || -> PyResult<_> {
            type Raw<'py> = (
                Bound<'py, PyAny>,
                Bound<'py, PyAny>,
                f64,
                u8,
                Option<Bound<'py, PyAny>>,
            );
            let (tiles_py, creatures_py, daylight, sleeping, noise_py): Raw<'_> = obs.extract()?;
            let mut tiles = [0i16; GRID.0 * GRID.1];
            copy_into(py, &tiles_py, &mut tiles)?;
            let flat: Vec<i16> = PyBuffer::<i16>::get(&creatures_py)?.to_vec(py)?;
            let creatures: Vec<[i16; 3]> =
                flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
            let noise = noise_py
                .map(|n| PyBuffer::<f64>::get(&n)?.to_vec(py))
                .transpose()?;
            Ok((tiles, creatures, daylight, sleeping, noise))
        };
        let (tiles, creatures, daylight, sleeping, noise) =
            grab().map_err(|e| CrafterError::from_py(py, e))?;
        let view = View {
            tiles: &tiles,
            creatures: &creatures,
            daylight,
            sleeping: sleeping != 0,
            noise: noise.as_deref(),
            inventory,
        };
        let start = Instant::now();
        renderer.render(&view, pixels)?;
        let ns = u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX);
        self.render_ns.fetch_add(ns, Ordering::Relaxed);
        Ok(())
    }

    /// Time spent drawing frames in Rust so far (zero where Crafter renders; the part of a
    /// step that Python spends gathering the view is not in it).
    pub fn render_time(&self) -> Duration {
        Duration::from_nanos(self.render_ns.load(Ordering::Relaxed))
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
            let obs = self
                .bridge
                .bind(py)
                .call_method1("reset", (seed,))
                .and_then(|obs| self.fill_state(py, state).map(|()| obs))
                .map_err(|e| CrafterError::from_py(py, e))?;
            self.frame_into(py, &obs, &state.inventory, pixels)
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
            let mut run = || -> PyResult<_> {
                let result = self.bridge.bind(py).call_method1("step", (action,))?;
                let (obs, done, dead): (Bound<'_, PyAny>, bool, bool) = result.extract()?;
                self.fill_state(py, state)?;
                Ok((obs, StepOutcome { done, dead }))
            };
            let (obs, outcome) = run().map_err(|e| CrafterError::from_py(py, e))?;
            self.frame_into(py, &obs, &state.inventory, pixels)?;
            Ok(outcome)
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
                renderer: self.renderer.clone(),
                render_ns: AtomicU64::new(0),
            })
        })
    }

    /// World size in tiles.
    pub fn world_size(&self) -> (u32, u32) {
        self.world_size
    }
}

/// The renderer from the bridge's `textures()` (Crafter's own, at the sizes it draws them).
fn load_renderer(bridge: &Bound<'_, PyAny>) -> Result<Renderer, CrafterError> {
    let py = bridge.py();
    let python = |e| CrafterError::from_py(py, e);
    type Named<'py> = Vec<(String, Bound<'py, PyAny>)>;
    let (tiles, icons, digits, vignette): (Named<'_>, Named<'_>, Named<'_>, Bound<'_, PyAny>) =
        bridge
            .call_method0("textures")
            .and_then(|t| t.extract())
            .map_err(python)?;
    let convert = |list: Named<'_>| -> Result<Vec<(String, Texture)>, CrafterError> {
        let mut out = Vec::with_capacity(list.len());
        for (name, array) in list {
            let buffer = PyBuffer::<u8>::get(&array).map_err(python)?;
            let (side, channels) = match buffer.shape() {
                [w, _, c] => (*w, *c),
                _ => (0, 0),
            };
            let data = buffer.to_vec(py).map_err(python)?;
            out.push((name.clone(), Texture::new(&name, side, channels, data)?));
        }
        Ok(out)
    };
    let vignette = PyBuffer::<f64>::get(&vignette)
        .and_then(|b| b.to_vec(py))
        .map_err(python)?;
    Ok(Renderer::new(
        convert(tiles)?,
        convert(icons)?,
        convert(digits)?,
        vignette,
    )?)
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
