//! `lsa_sim._native`: the simulator's batched pool ([`sim::pool::Pool`]) as a Python class. The
//! Python package around it (`python/lsa_sim`) adds the Gymnasium spaces and wrappers; this
//! module only moves bytes. Observations are written into a numpy buffer the caller owns, with
//! the GIL released while the envs step; every bad argument is a `ValueError` of one line.

use numpy::{
    PyArray1, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadwriteArrayDyn,
    PyUntypedArrayMethods,
};
use proto::{FRAME_BYTES, MapName, OBS_HEIGHT, OBS_WIDTH, PLANE_BYTES, STACK_BYTES};
use pyo3::exceptions::{PyIndexError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use sim::pool::{Pool, PoolConfig, PoolError};

fn value_error(e: PoolError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

fn parse_map(name: &str) -> PyResult<MapName> {
    name.parse().map_err(|_| {
        let known: Vec<&str> = MapName::ALL.iter().map(|m| m.as_str()).collect();
        PyValueError::new_err(format!(
            "unknown map {name:?}; the maps are {}",
            known.join(", ")
        ))
    })
}

/// A batch of simulators of one map (see `lsa_sim.make`).
#[pyclass(module = "lsa_sim._native")]
struct NativePool {
    pool: Pool,
}

/// The per-env results of the last reset or step, as numpy arrays.
type Reports<'py> = (
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray1<f32>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray1<i64>>,
);

/// An RGB picture, `(height, width, 3)`.
type Picture<'py> = Bound<'py, PyArray3<u8>>;

impl NativePool {
    fn obs_slice<'a>(&self, obs: &'a mut PyReadwriteArrayDyn<'_, u8>) -> PyResult<&'a mut [u8]> {
        let want = [self.pool.len(), 16, OBS_HEIGHT, OBS_WIDTH];
        if obs.shape() != want {
            return Err(PyValueError::new_err(format!(
                "observation buffer has shape {:?}, not {want:?}",
                obs.shape()
            )));
        }
        obs.as_slice_mut()
            .map_err(|_| PyValueError::new_err("observation buffer is not C-contiguous"))
    }

    fn env_index(&self, env_id: i64) -> PyResult<usize> {
        let n = self.pool.len();
        usize::try_from(env_id)
            .ok()
            .filter(|&i| i < n)
            .ok_or_else(|| PyIndexError::new_err(format!("env_id {env_id} not in 0..{n}")))
    }

    fn reports<'py>(&self, py: Python<'py>) -> Reports<'py> {
        let r = self.pool.reports();
        (
            PyArray1::from_iter(py, r.iter().map(|r| r.instruction as i64)),
            PyArray1::from_iter(py, r.iter().map(|r| r.reward)),
            PyArray1::from_iter(py, r.iter().map(|r| r.terminated)),
            PyArray1::from_iter(py, r.iter().map(|r| r.truncated)),
            PyArray1::from_iter(py, r.iter().map(|r| r.success)),
            PyArray1::from_iter(py, r.iter().map(|r| r.target as i64)),
            PyArray1::from_iter(py, r.iter().map(|r| r.elapsed as i64)),
        )
    }
}

#[pymethods]
impl NativePool {
    #[new]
    #[pyo3(signature = (map_name, num_envs, seed=0, num_threads=1, random_heading=false, autoreset=true))]
    fn new(
        map_name: &str,
        num_envs: i64,
        seed: u64,
        num_threads: i64,
        random_heading: bool,
        autoreset: bool,
    ) -> PyResult<Self> {
        let map = parse_map(map_name)?;
        if num_envs < 1 {
            return Err(PyValueError::new_err(format!(
                "num_envs must be at least 1, got {num_envs}"
            )));
        }
        if num_threads < 1 {
            return Err(PyValueError::new_err(format!(
                "num_threads must be at least 1, got {num_threads}"
            )));
        }
        let pool = Pool::new(&PoolConfig {
            map,
            num_envs: num_envs as usize,
            seed,
            num_threads: num_threads as usize,
            random_heading,
            autoreset,
        })
        .map_err(value_error)?;
        Ok(NativePool { pool })
    }

    /// Envs in the pool.
    fn __len__(&self) -> usize {
        self.pool.len()
    }

    /// Starts a new episode in every env, writes the first observations into `obs`, and
    /// returns the reports (instruction, reward, terminated, truncated, success, target,
    /// elapsed).
    #[pyo3(signature = (obs, seed=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        mut obs: PyReadwriteArrayDyn<'py, u8>,
        seed: Option<u64>,
    ) -> PyResult<Reports<'py>> {
        let out = self.obs_slice(&mut obs)?;
        let pool = &mut self.pool;
        py.detach(|| pool.reset(seed, out));
        Ok(self.reports(py))
    }

    /// Plays one action per env, writes the next observations into `obs`, and returns the
    /// reports as `reset` does.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray1<'py, i64>,
        mut obs: PyReadwriteArrayDyn<'py, u8>,
    ) -> PyResult<Reports<'py>> {
        let actions = actions
            .as_slice()
            .map_err(|_| PyValueError::new_err("actions are not contiguous"))?;
        let out = self.obs_slice(&mut obs)?;
        let pool = &mut self.pool;
        py.detach(|| pool.step(actions, out)).map_err(value_error)?;
        Ok(self.reports(py))
    }

    /// The instruction of each env's next episode (−1: draw it uniformly).
    fn set_instructions(&mut self, instructions: PyReadonlyArray1<'_, i64>) -> PyResult<()> {
        let instructions = instructions
            .as_slice()
            .map_err(|_| PyValueError::new_err("instructions are not contiguous"))?;
        self.pool
            .set_instructions(instructions)
            .map_err(value_error)
    }

    /// Env `env_id`'s current episode in world units (Doom's; y up): the agent's position and
    /// heading in degrees, and each target's index, class, difficulty and position.
    #[pyo3(signature = (env_id=0))]
    fn layout<'py>(&self, py: Python<'py>, env_id: i64) -> PyResult<Bound<'py, PyDict>> {
        let env = self.pool.env(self.env_index(env_id)?);
        let out = PyDict::new(py);
        let p = env.position();
        out.set_item("agent", (p.x, p.y, sim::bam_to_degrees(env.heading())))?;
        let targets: Vec<(usize, &str, &str, f64, f64)> = env
            .items()
            .iter()
            .enumerate()
            .map(|(k, item)| {
                let s = item.spec;
                (
                    k,
                    s.class.name(),
                    s.difficulty.name(),
                    item.pos.x,
                    item.pos.y,
                )
            })
            .collect();
        out.set_item("targets", targets)?;
        out.set_item("instruction", env.instruction())?;
        out.set_item("steps", env.steps())?;
        Ok(out)
    }

    /// Env `env_id`'s newest frame `(42, 42, 3)` and the map from above `(size, size, 3)`
    /// with its targets and the path of its current episode.
    #[pyo3(signature = (env_id=0, size=320))]
    fn render<'py>(
        &self,
        py: Python<'py>,
        env_id: i64,
        size: u32,
    ) -> PyResult<(Picture<'py>, Picture<'py>)> {
        let i = self.env_index(env_id)?;
        if !(64..=4096).contains(&size) {
            return Err(PyValueError::new_err(format!(
                "size {size} is not in 64..=4096 pixels"
            )));
        }
        let env = self.pool.env(i);
        let newest = &env.observation()[STACK_BYTES - FRAME_BYTES..];
        let frame: Vec<u8> = (0..PLANE_BYTES)
            .flat_map(|p| (0..3).map(move |c| newest[c * PLANE_BYTES + p]))
            .collect();
        let frame = PyArray1::from_vec(py, frame).reshape([OBS_HEIGHT, OBS_WIDTH, 3])?;
        let goal = self.pool.map().targets()[env.instruction()].class;
        let map = sim::top_down::top_down(
            env.geometry(),
            env.items(),
            goal,
            self.pool.path(i),
            sim::bam_to_degrees(env.heading()),
            size,
        )
        .map_err(PyValueError::new_err)?;
        let map = PyArray1::from_vec(py, map).reshape([size as usize, size as usize, 3])?;
        Ok((frame, map))
    }
}

/// The maps, in the paper's order.
#[pyfunction]
fn maps() -> Vec<&'static str> {
    MapName::ALL.iter().map(|m| m.as_str()).collect()
}

/// A map's targets (name and difficulty, in instruction order) and its time limit in steps.
#[pyfunction]
fn map_info<'py>(py: Python<'py>, map_name: &str) -> PyResult<Bound<'py, PyDict>> {
    let map = parse_map(map_name)?;
    let info = PyDict::new(py);
    let targets: Vec<(&str, &str)> = map
        .targets()
        .iter()
        .map(|t| (t.class.name(), t.difficulty.name()))
        .collect();
    info.set_item("name", map.as_str())?;
    info.set_item("targets", targets)?;
    info.set_item("max_steps", map.max_steps())?;
    Ok(info)
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<NativePool>()?;
    m.add_function(wrap_pyfunction!(maps, m)?)?;
    m.add_function(wrap_pyfunction!(map_info, m)?)?;
    Ok(())
}
