//! Python module `backends.cpu._native`: thin wrappers over `neuroblimp-kernel`.
//!
//! Only type and error conversion lives here. Panics never cross into Python as an abort:
//! PyO3 turns a Rust panic in any function of this module into `pyo3_runtime.PanicException`
//! (tested through `_panic_for_tests`). Long calls (`run`, `evaluate_population`) release the GIL.

mod error;

use error::{to_py, value_error};
use neuroblimp_kernel::episode::{self, flight, Episodes, Plant, Precision};
use neuroblimp_kernel::genome::{GenomeLayout, Span};
use neuroblimp_kernel::kernel::fixedpt::LifGroup;
use neuroblimp_kernel::{FixedSnnParams, Kernel, SnnParams, StateValue, COUNTER_NAMES};
use numpy::ndarray::Array2;
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArrayDyn,
    PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A 1-d float64 copy of `obj` (array or sequence of real numbers), with a clear error.
fn float_vec(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<f64>> {
    if let Ok(a) = obj.extract::<PyReadonlyArray1<f64>>() {
        return Ok(a.as_array().iter().copied().collect());
    }
    let py = obj.py();
    let np = py.import("numpy")?;
    let arr = np
        .call_method1("asarray", (obj,))
        .map_err(|_| value_error(format!("{what} must be an array of numbers")))?;
    let kind: String = arr.getattr("dtype")?.getattr("kind")?.extract()?;
    if !matches!(kind.as_str(), "f" | "i" | "u") {
        let dtype = arr.getattr("dtype")?.str()?.to_string();
        return Err(value_error(format!(
            "{what} must be real numbers (float64), got dtype {dtype}"
        )));
    }
    let arr = arr.call_method1("astype", ("float64",))?;
    let a: PyReadonlyArrayDyn<f64> = arr.extract()?;
    if a.ndim() != 1 {
        return Err(value_error(format!(
            "{what} must be 1-d, got shape {:?}",
            a.shape()
        )));
    }
    Ok(a.as_array().iter().copied().collect())
}

fn matrix(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<(Vec<f64>, usize, usize)> {
    let a: PyReadonlyArray2<f64> = obj
        .extract()
        .map_err(|_| value_error(format!("{what} must be a 2-d float64 array")))?;
    let (m, n) = (a.shape()[0], a.shape()[1]);
    Ok((a.as_array().iter().copied().collect(), m, n))
}

fn int_vec(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<i64>> {
    let a: PyReadonlyArrayDyn<i64> = obj
        .extract()
        .map_err(|_| value_error(format!("{what} must be an int64 array")))?;
    Ok(a.as_array().iter().copied().collect())
}

fn groups(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<LifGroup>> {
    let g = int_vec(obj, what)?;
    if g.len() % 5 != 0 {
        return Err(value_error(format!(
            "{what} must be (H, 5): du, dv, vth, bias, weight_exp"
        )));
    }
    Ok(g.chunks(5)
        .map(|c| LifGroup {
            du: c[0],
            dv: c[1],
            vth: c[2],
            bias: c[3],
            weight_exp: c[4] as i32,
        })
        .collect())
}

fn mode_f32(mode: &str) -> PyResult<bool> {
    match mode {
        "f64" => Ok(false),
        "f32" => Ok(true),
        _ => Err(value_error(format!(
            "mode must be 'f64' or 'f32' here, got {mode:?}"
        ))),
    }
}

fn counts_dict<'py>(py: Python<'py>, c: [u64; 13]) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in COUNTER_NAMES.iter().zip(c) {
        d.set_item(k, v)?;
    }
    Ok(d)
}

/// A compiled network: `step(error) -> u`, `run(errors) -> u`, `reset()`, counters, state.
#[pyclass(module = "backends.cpu._native", name = "Kernel")]
struct PyKernel {
    inner: Kernel,
    backend: String,
}

fn wrap(inner: Kernel) -> PyKernel {
    let backend = match inner.mode() {
        "f64" => "cpu",
        "f32" => "cpu-f32",
        _ => "cpu-fixed",
    };
    PyKernel {
        inner,
        backend: backend.to_string(),
    }
}

#[pymethods]
impl PyKernel {
    /// A float SNN; `w_in` is (H, N); `mode` "f64" or "f32".
    #[staticmethod]
    #[pyo3(signature = (edges, w_in, theta, tau_v, alpha_v, tau_t, alpha_t, w_out, u_max, mode = "f64"))]
    #[allow(clippy::too_many_arguments)]
    fn snn(
        edges: &Bound<'_, PyAny>,
        w_in: &Bound<'_, PyAny>,
        theta: &Bound<'_, PyAny>,
        tau_v: &Bound<'_, PyAny>,
        alpha_v: &Bound<'_, PyAny>,
        tau_t: &Bound<'_, PyAny>,
        alpha_t: &Bound<'_, PyAny>,
        w_out: &Bound<'_, PyAny>,
        u_max: f64,
        mode: &str,
    ) -> PyResult<Self> {
        let (w, _, n) = matrix(w_in, "w_in")?;
        let edges = float_vec(edges, "edges")?;
        if n != edges.len() + 1 {
            return Err(value_error(format!(
                "w_in has {n} columns, the encoder {} inputs",
                edges.len() + 1
            )));
        }
        let (theta, tau_v, alpha_v) = (
            float_vec(theta, "theta")?,
            float_vec(tau_v, "tau_v")?,
            float_vec(alpha_v, "alpha_v")?,
        );
        let (tau_t, alpha_t, w_out) = (
            float_vec(tau_t, "tau_t")?,
            float_vec(alpha_t, "alpha_t")?,
            float_vec(w_out, "w_out")?,
        );
        let p = SnnParams {
            edges: &edges,
            w_in: &w,
            theta: &theta,
            tau_v: &tau_v,
            alpha_v: &alpha_v,
            tau_t: &tau_t,
            alpha_t: &alpha_t,
            w_out: &w_out,
            u_max,
        };
        let k = if mode_f32(mode)? {
            Kernel::snn_f32(&p)
        } else {
            Kernel::snn_f64(&p)
        };
        Ok(wrap(k.map_err(to_py)?))
    }

    /// A quantized SNN, flattened per neuron: groups are (H, 5) int64 arrays of
    /// (du, dv, vth, bias, weight_exp); see FORMATS.md, "Quantized networks".
    #[staticmethod]
    #[allow(clippy::too_many_arguments)]
    fn snn_fixed(
        edges: &Bound<'_, PyAny>,
        w_q: &Bound<'_, PyAny>,
        hidden: &Bound<'_, PyAny>,
        a_q: &Bound<'_, PyAny>,
        traces: &Bound<'_, PyAny>,
        w_out_q: &Bound<'_, PyAny>,
        shift: u32,
        lut: &Bound<'_, PyAny>,
        u_max: f64,
    ) -> PyResult<Self> {
        let edges = float_vec(edges, "edges")?;
        let (w_q, a_q, w_out_q, lut) = (
            int_vec(w_q, "w_q")?,
            int_vec(a_q, "a_q")?,
            int_vec(w_out_q, "w_out_q")?,
            int_vec(lut, "lut")?,
        );
        let p = FixedSnnParams {
            edges: &edges,
            w_q: &w_q,
            hidden: groups(hidden, "hidden")?,
            a_q: &a_q,
            traces: groups(traces, "traces")?,
            w_out_q: &w_out_q,
            shift,
            lut: &lut,
            u_max,
        };
        Ok(wrap(Kernel::snn_fixed(&p).map_err(to_py)?))
    }

    /// An ANN from [(W, b), ...]; the last layer is the clamped linear output.
    #[staticmethod]
    #[pyo3(signature = (layers, u_max, mode = "f64"))]
    fn ann(
        layers: Vec<(Bound<'_, PyAny>, Bound<'_, PyAny>)>,
        u_max: f64,
        mode: &str,
    ) -> PyResult<Self> {
        let mut owned = Vec::new();
        for (i, (w, b)) in layers.iter().enumerate() {
            let (w, m, n) = matrix(w, &format!("layer {i} weights"))?;
            owned.push((w, m, n, float_vec(b, &format!("layer {i} bias"))?));
        }
        let refs: Vec<_> = owned
            .iter()
            .map(|(w, m, n, b)| (w.as_slice(), *m, *n, b.as_slice()))
            .collect();
        Ok(wrap(
            Kernel::ann(&refs, u_max, mode_f32(mode)?).map_err(to_py)?,
        ))
    }

    #[staticmethod]
    #[pyo3(signature = (kp, ki, kd, dt, u_max, mode = "f64"))]
    fn pid(kp: f64, ki: f64, kd: f64, dt: f64, u_max: f64, mode: &str) -> PyResult<Self> {
        Ok(wrap(
            Kernel::pid(kp, ki, kd, dt, u_max, mode_f32(mode)?).map_err(to_py)?,
        ))
    }

    /// Steps between an error and the u it produces (none: the step is zero-latency).
    #[getter]
    fn latency(&self) -> u32 {
        0
    }

    #[getter]
    fn backend(&self) -> &str {
        &self.backend
    }

    #[getter]
    fn kind(&self) -> &str {
        self.inner.kind()
    }

    #[getter]
    fn mode(&self) -> &str {
        self.inner.mode()
    }

    /// Hidden spikes of the last step (bool array), or None for ANN and PID.
    #[getter]
    fn last_spikes<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<bool>>> {
        (self.inner.kind() == "snn").then(|| self.inner.last_spikes().to_vec().into_pyarray(py))
    }

    fn reset(&mut self) {
        self.inner.reset();
    }

    /// One control step; a NaN or infinite error raises ValueError.
    fn step(&mut self, error: f64) -> PyResult<f64> {
        self.inner.step(error).map_err(to_py)
    }

    /// u for each error (1-d); all errors are checked before the first step.
    fn run<'py>(
        &mut self,
        py: Python<'py>,
        errors: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let e = float_vec(errors, "errors")?;
        let inner = &mut self.inner;
        let out = py.detach(move || {
            let mut out = vec![0.0; e.len()];
            inner.run(&e, &mut out).map(|_| out)
        });
        Ok(out.map_err(to_py)?.into_pyarray(py))
    }

    /// {"u": (T,), "spikes": (T, H) bool} (spikes only for an SNN).
    fn run_record<'py>(
        &mut self,
        py: Python<'py>,
        errors: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let e = float_vec(errors, "errors")?;
        let h = self.inner.n_hidden();
        let inner = &mut self.inner;
        let (u, z) = py
            .detach(move || {
                let mut u = vec![0.0; e.len()];
                let mut z = vec![false; e.len() * h];
                inner.run_record(&e, &mut u, &mut z).map(|_| (u, z))
            })
            .map_err(to_py)?;
        let d = PyDict::new(py);
        let t = u.len();
        d.set_item("u", u.into_pyarray(py))?;
        if h > 0 {
            let z = Array2::from_shape_vec((t, h), z).map_err(|e| value_error(e.to_string()))?;
            d.set_item("spikes", z.into_pyarray(py))?;
        }
        Ok(d)
    }

    /// SPEC's op counters summed since the last reset.
    fn counters<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        counts_dict(py, self.inner.counters())
    }

    /// SPEC's op counters of the last step.
    fn step_counters<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        counts_dict(py, self.inner.step_counters())
    }

    /// The state as {name: array} (float64 arrays; int64 in fixed mode; PID's `started` a bool).
    fn get_state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (name, v) in self.inner.state() {
            match v {
                StateValue::Float(a) => d.set_item(name, a.into_pyarray(py))?,
                StateValue::Int(a) => d.set_item(name, a.into_pyarray(py))?,
                StateValue::Bool(b) => d.set_item(name, b)?,
            }
        }
        Ok(d)
    }

    /// Set state from a dict like `get_state()` returns (any subset of its names).
    fn set_state(&mut self, state: &Bound<'_, PyDict>) -> PyResult<()> {
        let current = self.inner.state();
        for (key, value) in state.iter() {
            let name: String = key.extract()?;
            let Some((_, cur)) = current.iter().find(|(n, _)| *n == name) else {
                let names: Vec<_> = current.iter().map(|(n, _)| *n).collect();
                return Err(value_error(format!(
                    "unknown state {name:?} (this kernel has {names:?})"
                )));
            };
            let v = match cur {
                StateValue::Float(_) => StateValue::Float(float_vec(&value, &name)?),
                StateValue::Int(_) => StateValue::Int(int_vec(&value, &name)?),
                StateValue::Bool(_) => StateValue::Bool(value.extract()?),
            };
            self.inner.set_state(&name, v).map_err(to_py)?;
        }
        Ok(())
    }

    fn __repr__(&self) -> String {
        format!(
            "<Kernel {} {} ({})>",
            self.inner.kind(),
            self.inner.mode(),
            self.backend
        )
    }
}

/// `snnir.genome.Layout.native()`: the genome layout the evaluator reads.
#[derive(FromPyObject)]
#[pyo3(from_item_all)]
struct NativeLayout {
    kind: String,
    size: usize,
    fields: std::collections::HashMap<String, (usize, usize)>,
    edges: Vec<f64>,
    hidden: Vec<usize>,
    u_max: f64,
    dt: f64,
}

/// RMSAE (N, R) of each genome on each episode (SPEC section 5; +inf where it diverged), the
/// controllers in `precision` ("f64", or "f32" for search).
#[pyfunction]
#[pyo3(signature = (layout, genomes, plant, references, noise_std, seed, parallel=true, precision="f64"))]
#[allow(clippy::too_many_arguments)]
fn evaluate_population<'py>(
    py: Python<'py>,
    layout: NativeLayout,
    genomes: &Bound<'py, PyAny>,
    plant: (f64, f64, f64, f64),
    references: &Bound<'py, PyAny>,
    noise_std: f64,
    seed: u64,
    parallel: bool,
    precision: &str,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let precision = Precision::parse(precision).map_err(to_py)?;
    let none = episode::spec::Extras {
        delay: 0,
        dropout: &[],
    };
    plain_episodes(
        py,
        (
            layout, genomes, plant, references, noise_std, seed, parallel,
        ),
        |lay, g, plant, ep, parallel| {
            episode::spec::evaluate(lay, g, plant, ep, none, precision, parallel).map(|s| s.rmsae)
        },
    )
}

/// `evaluate_population` on the evaluator before issue 19 (`episode::baseline`), for
/// `bench/kernel.py`'s side-by-side figures; the same values, bit for bit.
#[pyfunction]
#[pyo3(signature = (layout, genomes, plant, references, noise_std, seed, parallel=true))]
#[allow(clippy::too_many_arguments)]
fn evaluate_population_baseline<'py>(
    py: Python<'py>,
    layout: NativeLayout,
    genomes: &Bound<'py, PyAny>,
    plant: (f64, f64, f64, f64),
    references: &Bound<'py, PyAny>,
    noise_std: f64,
    seed: u64,
    parallel: bool,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    plain_episodes(
        py,
        (
            layout, genomes, plant, references, noise_std, seed, parallel,
        ),
        episode::baseline::evaluate_population,
    )
}

type PlainArgs<'a, 'py> = (
    NativeLayout,
    &'a Bound<'py, PyAny>,
    (f64, f64, f64, f64),
    &'a Bound<'py, PyAny>,
    f64,
    u64,
    bool,
);

fn plain_episodes<'py>(
    py: Python<'py>,
    (layout, genomes, plant, references, noise_std, seed, parallel): PlainArgs<'_, 'py>,
    eval: impl Fn(&GenomeLayout, &[f64], Plant, &Episodes, bool) -> neuroblimp_kernel::Result<Vec<f64>>
        + Sync,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (g, n, p) = matrix(genomes, "genomes")?;
    let (refs, r, t) = matrix(references, "references")?;
    let lay = native_layout(&layout, p)?;
    let plant = Plant {
        d1: plant.0,
        d2: plant.1,
        n1: plant.2,
        n2: plant.3,
    };
    let out = py
        .detach(|| {
            let ep = Episodes {
                refs: &refs,
                n_episodes: r,
                n_steps: t,
                noise_std,
                seed,
            };
            eval(&lay, &g, plant, &ep, parallel)
        })
        .map_err(to_py)?;
    let a = Array2::from_shape_vec((n, r), out).map_err(|e| value_error(e.to_string()))?;
    Ok(a.into_pyarray(py))
}

/// `snnir.flight.FlightModel` resolved for R episodes (`backends.cpu._flight_args`).
#[derive(FromPyObject)]
#[pyo3(from_item_all)]
struct FlightArgs {
    dt: f64,
    fine_steps: usize,
    plants: Vec<(f64, f64, f64, f64)>,
    h0: Vec<f64>,
    floor: f64,
    frames: Vec<(usize, f64, usize)>,
    radar: (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>),
    noise_std: f64,
    dropout: f64,
    filter_method: String,
    filter: (usize, usize, usize, f64, f64, f64, usize, (f64, f64)),
    actuator: (f64, f64, f64, f64, u32, f64, f64, f64, f64),
    supervisor: (f64, f64, f64, f64, u32, (f64, f64), f64),
}

impl FlightArgs {
    fn model(self) -> PyResult<flight::FlightModel> {
        let method = match self.filter_method.as_str() {
            "median" => flight::FilterMethod::Median,
            "authors" => flight::FilterMethod::Authors,
            "none" => flight::FilterMethod::Last,
            m => return Err(value_error(format!("unknown filter {m:?}"))),
        };
        let f = self.filter;
        let a = self.actuator;
        let s = self.supervisor;
        Ok(flight::FlightModel {
            dt: self.dt,
            fine_steps: self.fine_steps,
            plants: self.plants.iter().map(|p| [p.0, p.1, p.2, p.3]).collect(),
            h0: self.h0,
            floor: self.floor,
            frames: self
                .frames
                .iter()
                .map(|&(tick, t, j)| flight::Frame { tick, t, j })
                .collect(),
            radar: flight::RadarTable {
                altitude: self.radar.0,
                p_valid: self.radar.1,
                bias: self.radar.2,
                sd: self.radar.3,
            },
            noise_std: self.noise_std,
            dropout: self.dropout,
            filter: flight::FilterSpec {
                method,
                window: f.0,
                keep: f.1,
                min_readings: f.2,
                max_climb_rate: f.3,
                margin: f.4,
                stale_timeout: f.5,
                reacquire: f.6,
                gate: f.7,
            },
            actuator: flight::ActuatorSpec {
                u_max: a.0,
                speed_max: a.1,
                dead_zone: a.2,
                hysteresis: a.3,
                duty_levels: a.4,
                servo_flip_s: a.5,
                up_deg: a.6,
                down_deg: a.7,
                substep: a.8,
            },
            supervisor: flight::SupervisorSpec {
                stale_timeout: s.0,
                zero_s: s.1,
                descent_u: s.2,
                descent_s: s.3,
                resume_valid: s.4,
                envelope: s.5,
                envelope_u: s.6,
            },
        })
    }
}

/// The kernel's layout of `layout`, for genomes of `p` numbers.
fn native_layout(layout: &NativeLayout, p: usize) -> PyResult<GenomeLayout<'_>> {
    let fields: Vec<(&str, Span)> = layout
        .fields
        .iter()
        .map(|(k, &(offset, len))| (k.as_str(), Span { offset, len }))
        .collect();
    let lay = GenomeLayout::new(
        &layout.kind,
        layout.size,
        &fields,
        &layout.edges,
        &layout.hidden,
        layout.u_max,
        layout.dt,
    )
    .map_err(to_py)?;
    if p != lay.size {
        return Err(value_error(format!(
            "a {} genome has {} numbers, got {p}",
            layout.kind, lay.size
        )));
    }
    Ok(lay)
}

/// Flight-model episodes (SPEC section 5b): (RMSAE (N, R), total variation of u (N, R)).
#[pyfunction]
#[pyo3(signature = (layout, genomes, model, references, seed, parallel=true))]
#[allow(clippy::type_complexity)]
fn evaluate_flight<'py>(
    py: Python<'py>,
    layout: NativeLayout,
    genomes: &Bound<'py, PyAny>,
    model: FlightArgs,
    references: &Bound<'py, PyAny>,
    seed: u64,
    parallel: bool,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
    let (g, n, p) = matrix(genomes, "genomes")?;
    let (refs, r, k) = matrix(references, "references")?;
    let lay = native_layout(&layout, p)?;
    let model = model.model()?;
    let out = py
        .detach(|| {
            let fl = flight::Flight {
                model: &model,
                refs: &refs,
                n_episodes: r,
                n_ticks: k,
                seed,
            };
            flight::evaluate(&lay, &g, &fl, parallel)
        })
        .map_err(to_py)?;
    let a = Array2::from_shape_vec((n, r), out.rmsae).map_err(|e| value_error(e.to_string()))?;
    let b = Array2::from_shape_vec((n, r), out.tv).map_err(|e| value_error(e.to_string()))?;
    Ok((a.into_pyarray(py), b.into_pyarray(py)))
}

/// SPEC's episode with delay, dropout and the total variation of u: (RMSAE, TV), (N, R) each.
#[pyfunction]
#[pyo3(signature = (layout, genomes, plant, references, noise_std, seed, delay, dropout, parallel=true, precision="f64"))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn evaluate_episodes<'py>(
    py: Python<'py>,
    layout: NativeLayout,
    genomes: &Bound<'py, PyAny>,
    plant: (f64, f64, f64, f64),
    references: &Bound<'py, PyAny>,
    noise_std: f64,
    seed: u64,
    delay: usize,
    dropout: Option<PyReadonlyArray2<'py, bool>>,
    parallel: bool,
    precision: &str,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
    let precision = Precision::parse(precision).map_err(to_py)?;
    let (g, n, p) = matrix(genomes, "genomes")?;
    let (refs, r, t) = matrix(references, "references")?;
    let lay = native_layout(&layout, p)?;
    let mask: Vec<bool> = dropout
        .map(|d| d.as_array().iter().copied().collect())
        .unwrap_or_default();
    let plant = Plant {
        d1: plant.0,
        d2: plant.1,
        n1: plant.2,
        n2: plant.3,
    };
    let out = py
        .detach(|| {
            let ep = Episodes {
                refs: &refs,
                n_episodes: r,
                n_steps: t,
                noise_std,
                seed,
            };
            let ex = episode::spec::Extras {
                delay,
                dropout: &mask,
            };
            episode::spec::evaluate(&lay, &g, plant, &ep, ex, precision, parallel)
        })
        .map_err(to_py)?;
    let a = Array2::from_shape_vec((n, r), out.rmsae).map_err(|e| value_error(e.to_string()))?;
    let b = Array2::from_shape_vec((n, r), out.tv).map_err(|e| value_error(e.to_string()))?;
    Ok((a.into_pyarray(py), b.into_pyarray(py)))
}

/// The flight model's draws (error, valid, dropout, noise), each (R, F), for tests.
#[pyfunction]
#[allow(clippy::type_complexity)]
fn flight_draws<'py>(
    py: Python<'py>,
    seed: u64,
    n_episodes: usize,
    n_frames: usize,
) -> PyResult<Vec<Bound<'py, PyArray2<f64>>>> {
    let d = flight::Draws::new(seed, n_episodes, n_frames, true, true);
    [d.error, d.valid, d.dropout, d.noise]
        .into_iter()
        .map(|v| {
            Array2::from_shape_vec((n_episodes, n_frames), v)
                .map(|a| a.into_pyarray(py))
                .map_err(|e| value_error(e.to_string()))
        })
        .collect()
}

/// SPEC's uniform for (seed, episode, steps) (tests compare it with snnir.noise).
#[pyfunction]
fn uniform<'py>(
    py: Python<'py>,
    seed: u64,
    episode: u64,
    n_steps: usize,
) -> Bound<'py, PyArray1<f64>> {
    let v: Vec<f64> = (0..n_steps as u64)
        .map(|k| neuroblimp_kernel::noise::uniform(seed, episode, k))
        .collect();
    v.into_pyarray(py)
}

/// SPEC's standard Gaussian for (seed, episode, steps) (tests compare it with snnir.noise).
#[pyfunction]
fn gaussian<'py>(
    py: Python<'py>,
    seed: u64,
    episode: u64,
    n_steps: usize,
) -> Bound<'py, PyArray1<f64>> {
    let v: Vec<f64> = (0..n_steps as u64)
        .map(|k| neuroblimp_kernel::noise::gaussian(seed, episode, k))
        .collect();
    v.into_pyarray(py)
}

/// The evaluator's vectorized tanh (tests compare it with numpy).
#[pyfunction]
fn fast_tanh<'py>(py: Python<'py>, x: PyReadonlyArray1<'py, f64>) -> Bound<'py, PyArray1<f64>> {
    let v: Vec<f64> = x
        .as_array()
        .iter()
        .map(|&a| neuroblimp_kernel::tanh::tanh(a))
        .collect();
    v.into_pyarray(py)
}

/// Panics on purpose: tests check that a panic becomes a Python exception, not an abort.
#[pyfunction]
fn _panic_for_tests(in_thread_pool: bool) -> PyResult<()> {
    if in_thread_pool {
        rayon_panic();
    }
    panic!("deliberate panic for tests")
}

fn rayon_panic() {
    let v: Vec<u64> = (0..64).collect();
    let _ = neuroblimp_kernel::episode::parallel_allowed();
    std::thread::scope(|s| {
        s.spawn(|| {
            v.iter()
                .for_each(|&k| assert!(k < 63, "deliberate panic in a worker thread"))
        })
        .join()
        .unwrap_or_else(|e| std::panic::resume_unwind(e));
    });
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("IR_VERSION", neuroblimp_kernel::IR_VERSION)?;
    m.add("NODE_TYPES", neuroblimp_kernel::NODE_TYPES.to_vec())?;
    m.add("COUNTERS", COUNTER_NAMES.to_vec())?;
    m.add("LANES", episode::LANES)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<PyKernel>()?;
    m.add_function(wrap_pyfunction!(evaluate_population, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate_population_baseline, m)?)?;
    m.add_function(wrap_pyfunction!(gaussian, m)?)?;
    m.add_function(wrap_pyfunction!(uniform, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate_flight, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate_episodes, m)?)?;
    m.add_function(wrap_pyfunction!(flight_draws, m)?)?;
    m.add_function(wrap_pyfunction!(fast_tanh, m)?)?;
    m.add_function(wrap_pyfunction!(_panic_for_tests, m)?)?;
    Ok(())
}
