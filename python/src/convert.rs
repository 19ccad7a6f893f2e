//! Observations and infos between the Rust types and Python dicts of numpy
//! arrays.
//!
//! Rust to Python moves each buffer into numpy (the current image, depth,
//! flow and mask: numpy then owns the Rust allocation) and copies only what
//! every observation must carry as an array of its own although Rust shares
//! it between steps: the goal's image and depth.

use std::sync::Arc;

use mpcvs_env::{
    DepthImage, EnvConfig, FlowField, Info, Intrinsics, Observation, Privileged, RgbImage,
    StopReason, Twist,
};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use numpy::ndarray::{Array2, Array3};
use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// The privileged part of an observation as a Python environment shows it.
/// Depths must be 0 where invalid (as the renderer's are).
pub struct PrivilegedView {
    pub depth: DepthImage,
    /// Absent when the depth shown is an estimate (the goal has none).
    pub goal_depth: Option<Arc<DepthImage>>,
    pub flow_to_goal: Option<FlowField>,
    /// The flow is `[0, 0]` wherever it is invalid already (as the exact
    /// flow is); else those entries are zeroed on the way.
    pub flow_zeroed: bool,
}

fn shape_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(format!("image buffer does not match its size: {e}"))
}

/// An RGB image as a `(H, W, 3)` uint8 array, taking the buffer.
pub fn rgb_array(py: Python<'_>, img: RgbImage) -> PyResult<Bound<'_, PyArray3<u8>>> {
    let (w, h) = (img.width as usize, img.height as usize);
    let a = Array3::from_shape_vec((h, w, 3), img.rgb).map_err(shape_error)?;
    Ok(PyArray3::from_owned_array(py, a))
}

/// Metric depth (0 where invalid) as a `(H, W)` float32 array, taking the
/// buffer.
fn depth_array(
    py: Python<'_>,
    w: u32,
    h: u32,
    depth_m: Vec<f32>,
) -> PyResult<Bound<'_, PyArray2<f32>>> {
    let a = Array2::from_shape_vec((h as usize, w as usize), depth_m).map_err(shape_error)?;
    Ok(PyArray2::from_owned_array(py, a))
}

/// A mask as a `(H, W)` uint8 array of 0 and 1, taking the buffer.
fn mask_array(
    py: Python<'_>,
    w: u32,
    h: u32,
    mask: Vec<bool>,
) -> PyResult<Bound<'_, PyArray2<u8>>> {
    let mut mask = std::mem::ManuallyDrop::new(mask);
    let (ptr, len, cap) = (mask.as_mut_ptr(), mask.len(), mask.capacity());
    // SAFETY: `bool` and `u8` have the same size and alignment, so the
    // allocation's layout is the same for both element types, and every
    // bool is a valid u8 (0 or 1). The Vec<bool> is not used again.
    let bytes = unsafe { Vec::from_raw_parts(ptr.cast::<u8>(), len, cap) };
    let a = Array2::from_shape_vec((h as usize, w as usize), bytes).map_err(shape_error)?;
    Ok(PyArray2::from_owned_array(py, a))
}

/// A flow field as numpy arrays.
struct FlowArrays<'py> {
    /// `(H, W, 2)` float32 pixels, 0 where unknown.
    flow: Bound<'py, PyArray3<f32>>,
    /// `(H, W)` uint8 0/1.
    valid: Bound<'py, PyArray2<u8>>,
}

fn flow_arrays(py: Python<'_>, f: FlowField, zeroed: bool) -> PyResult<FlowArrays<'_>> {
    let (w, h) = (f.width, f.height);
    let mut pairs = f.flow_px;
    if !zeroed {
        for (v, &ok) in pairs.iter_mut().zip(&f.valid) {
            *v = if ok { *v } else { [0.0, 0.0] };
        }
    }
    let mut pairs = std::mem::ManuallyDrop::new(pairs);
    let (ptr, len, cap) = (pairs.as_mut_ptr(), pairs.len(), pairs.capacity());
    // SAFETY: `[f32; 2]` is two f32 with no padding and the alignment of
    // f32, so an allocation of `cap` pairs is one of `2 cap` floats with
    // the same layout; the Vec of pairs is not used again.
    let flat = unsafe { Vec::from_raw_parts(ptr.cast::<f32>(), 2 * len, 2 * cap) };
    let a = Array3::from_shape_vec((h as usize, w as usize, 2), flat).map_err(shape_error)?;
    Ok(FlowArrays {
        flow: PyArray3::from_owned_array(py, a),
        valid: mask_array(py, w, h, f.valid)?,
    })
}

/// The observation dict: `rgb`, `goal_rgb`, `executed`, and with a
/// privileged view `depth`, `goal_depth` (when known), `flow_to_goal` and
/// `flow_valid`.
pub fn observation_dict<'py>(
    py: Python<'py>,
    rgb: RgbImage,
    goal_rgb: &RgbImage,
    executed: Option<Twist>,
    privileged: Option<PrivilegedView>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let (w, h) = (rgb.width, rgb.height);
    d.set_item("rgb", rgb_array(py, rgb)?)?;
    d.set_item("goal_rgb", rgb_array(py, goal_rgb.clone())?)?;
    let executed = executed.map_or([0.0; 6], |t| t.to_array().map(|v| v as f32));
    d.set_item("executed", PyArray1::from_slice(py, &executed))?;
    if let Some(p) = privileged {
        d.set_item("depth", depth_array(py, w, h, p.depth.depth_m)?)?;
        if let Some(g) = p.goal_depth {
            d.set_item("goal_depth", depth_array(py, w, h, g.depth_m.clone())?)?;
        }
        let flow = p.flow_to_goal.unwrap_or_else(|| FlowField {
            width: w,
            height: h,
            flow_px: vec![[0.0; 2]; w as usize * h as usize],
            valid: vec![false; w as usize * h as usize],
        });
        let arrays = flow_arrays(py, flow, p.flow_zeroed)?;
        d.set_item("flow_to_goal", arrays.flow)?;
        d.set_item("flow_valid", arrays.valid)?;
    }
    Ok(d)
}

/// `{"fx", "fy", "cx", "cy", "width", "height"}`.
pub fn intrinsics_dict<'py>(py: Python<'py>, k: &Intrinsics) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("fx", k.fx)?;
    d.set_item("fy", k.fy)?;
    d.set_item("cx", k.cx)?;
    d.set_item("cy", k.cy)?;
    d.set_item("width", k.width)?;
    d.set_item("height", k.height)?;
    Ok(d)
}

fn set_pose(d: &Bound<'_, PyDict>, prefix: &str, pose: &Isometry3<f64>) -> PyResult<()> {
    let py = d.py();
    let t = pose.translation.vector;
    let q = pose.rotation;
    d.set_item(
        format!("{prefix}position_m"),
        PyArray1::from_slice(py, &[t.x, t.y, t.z]),
    )?;
    d.set_item(
        format!("{prefix}quaternion_wxyz"),
        PyArray1::from_slice(py, &[q.w, q.i, q.j, q.k]),
    )?;
    Ok(())
}

/// The info dict after a reset or a step (see the Python package's docs for
/// each key); `intrinsics` are the observation's (the camera as the agent is
/// told it is). With `world_from_goal` (privileged) also the poses.
pub fn info_dict<'py>(
    py: Python<'py>,
    info: &Info,
    config: &EnvConfig,
    intrinsics: &Intrinsics,
    world_from_goal: Option<&Isometry3<f64>>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("photometric_error", info.photometric_error)?;
    d.set_item("t_error_m", info.t_error_m)?;
    d.set_item("r_error_deg", info.r_error_deg)?;
    d.set_item("converged", info.reason == Some(StopReason::Converged))?;
    d.set_item("collision", info.collided)?;
    d.set_item("reason", info.reason.map(StopReason::as_str))?;
    d.set_item("step", info.step)?;
    d.set_item("dt_s", config.dt_s)?;
    d.set_item("saturated", info.saturated)?;
    d.set_item(
        "executed",
        PyArray1::from_slice(py, &info.limited.to_array()),
    )?;
    d.set_item("intrinsics", intrinsics_dict(py, intrinsics)?)?;
    if let Some(goal) = world_from_goal {
        set_pose(&d, "", &info.world_from_camera)?;
        set_pose(&d, "goal_", goal)?;
    }
    Ok(d)
}

fn missing(dict: &str, key: &str, hint: &str) -> PyErr {
    PyValueError::new_err(format!("{dict} has no `{key}`{hint}"))
}

fn describe(any: &Bound<'_, PyAny>) -> String {
    match any.cast::<PyUntypedArray>() {
        Ok(a) => format!(
            "a {} array of shape {:?}",
            a.dtype()
                .str()
                .map(|s| s.to_string())
                .unwrap_or_else(|_| "?".into()),
            a.shape()
        ),
        Err(_) => format!(
            "a {}",
            any.get_type()
                .name()
                .map(|n| n.to_string())
                .unwrap_or_else(|_| "?".into())
        ),
    }
}

fn item<'py>(d: &Bound<'py, PyDict>, dict: &str, key: &str) -> PyResult<Bound<'py, PyAny>> {
    d.get_item(key)?.ok_or_else(|| {
        missing(
            dict,
            key,
            ": pass the dicts the environment returned, unchanged",
        )
    })
}

fn wrong(key: &str, want: &str, got: &Bound<'_, PyAny>) -> PyErr {
    PyValueError::new_err(format!(
        "obs[\"{key}\"] must be {want}, got {}",
        describe(got)
    ))
}

fn u8_image(d: &Bound<'_, PyDict>, key: &str, k: &Intrinsics) -> PyResult<RgbImage> {
    let any = item(d, "obs", key)?;
    let want = format!("a uint8 array of shape ({}, {}, 3)", k.height, k.width);
    let a = any
        .cast::<PyArray3<u8>>()
        .map_err(|_| wrong(key, &want, &any))?;
    if a.shape() != [k.height as usize, k.width as usize, 3] {
        return Err(wrong(key, &want, &any));
    }
    Ok(RgbImage {
        width: k.width,
        height: k.height,
        rgb: a.readonly().as_array().iter().copied().collect(),
    })
}

fn f32_plane(
    d: &Bound<'_, PyDict>,
    key: &str,
    k: &Intrinsics,
    channels: usize,
) -> PyResult<Vec<f32>> {
    let any = item(d, "obs", key)?;
    let (h, w) = (k.height as usize, k.width as usize);
    if channels == 1 {
        let want = format!("a float32 array of shape ({h}, {w})");
        let a = any
            .cast::<PyArray2<f32>>()
            .map_err(|_| wrong(key, &want, &any))?;
        if a.shape() != [h, w] {
            return Err(wrong(key, &want, &any));
        }
        Ok(a.readonly().as_array().iter().copied().collect())
    } else {
        let want = format!("a float32 array of shape ({h}, {w}, {channels})");
        let a = any
            .cast::<PyArray3<f32>>()
            .map_err(|_| wrong(key, &want, &any))?;
        if a.shape() != [h, w, channels] {
            return Err(wrong(key, &want, &any));
        }
        Ok(a.readonly().as_array().iter().copied().collect())
    }
}

fn depth_image(d: &Bound<'_, PyDict>, key: &str, k: &Intrinsics) -> PyResult<DepthImage> {
    let depth_m = f32_plane(d, key, k, 1)?;
    let valid = depth_m.iter().map(|z| z.is_finite() && *z > 0.0).collect();
    Ok(DepthImage {
        width: k.width,
        height: k.height,
        depth_m,
        valid,
    })
}

fn mask(d: &Bound<'_, PyDict>, key: &str, k: &Intrinsics) -> PyResult<Vec<bool>> {
    let any = item(d, "obs", key)?;
    let (h, w) = (k.height as usize, k.width as usize);
    let want = format!("a uint8 or bool array of shape ({h}, {w})");
    if let Ok(a) = any.cast::<PyArray2<bool>>()
        && a.shape() == [h, w]
    {
        return Ok(a.readonly().as_array().iter().copied().collect());
    }
    let a = any
        .cast::<PyArray2<u8>>()
        .map_err(|_| wrong(key, &want, &any))?;
    if a.shape() != [h, w] {
        return Err(wrong(key, &want, &any));
    }
    Ok(a.readonly().as_array().iter().map(|&v| v != 0).collect())
}

fn f64_vector<const N: usize>(d: &Bound<'_, PyDict>, key: &str) -> PyResult<Option<[f64; N]>> {
    let Some(any) = d.get_item(key)? else {
        return Ok(None);
    };
    let v: Vec<f64> = any.extract().map_err(|_| {
        PyValueError::new_err(format!(
            "info[\"{key}\"] must hold {N} numbers, got {}",
            describe(&any)
        ))
    })?;
    v.try_into().map(Some).map_err(|v: Vec<f64>| {
        PyValueError::new_err(format!(
            "info[\"{key}\"] must hold {N} numbers, got {}",
            v.len()
        ))
    })
}

fn pose(d: &Bound<'_, PyDict>, prefix: &str) -> PyResult<Option<Isometry3<f64>>> {
    let t = f64_vector::<3>(d, &format!("{prefix}position_m"))?;
    let q = f64_vector::<4>(d, &format!("{prefix}quaternion_wxyz"))?;
    Ok(match (t, q) {
        (Some(t), Some(q)) => {
            // The environment wrote a unit quaternion; taking it as is keeps
            // the pose bit for bit.
            let q = UnitQuaternion::new_unchecked(Quaternion::new(q[0], q[1], q[2], q[3]));
            Some(Isometry3::from_parts(
                Translation3::new(t[0], t[1], t[2]),
                q,
            ))
        }
        _ => None,
    })
}

/// The intrinsics an info dict carries.
pub fn intrinsics_from_info(info: &Bound<'_, PyDict>) -> PyResult<Intrinsics> {
    let any = item(info, "info", "intrinsics")?;
    let k = any.cast::<PyDict>().map_err(|_| {
        PyValueError::new_err(
            "info[\"intrinsics\"] must be a dict with fx, fy, cx, cy, width, height",
        )
    })?;
    let get = |key: &str| -> PyResult<Bound<'_, PyAny>> { item(k, "info[\"intrinsics\"]", key) };
    let f = |key: &str| -> PyResult<f64> {
        get(key)?.extract().map_err(|_| {
            PyValueError::new_err(format!("info[\"intrinsics\"][\"{key}\"] must be a number"))
        })
    };
    let n = |key: &str| -> PyResult<u32> {
        get(key)?.extract().map_err(|_| {
            PyValueError::new_err(format!(
                "info[\"intrinsics\"][\"{key}\"] must be a positive integer"
            ))
        })
    };
    Intrinsics::new(
        n("width")?,
        n("height")?,
        f("fx")?,
        f("fy")?,
        f("cx")?,
        f("cy")?,
    )
    .map_err(crate::errors::env_error)
}

/// What the Python dicts hold, as the Rust agents' [`Observation`]. Only the
/// privileged parts listed are read (they must be present); the others are
/// left empty.
pub fn observation_from_dicts(
    obs: &Bound<'_, PyDict>,
    info: &Bound<'_, PyDict>,
    needs: &mpcvs_agents::PrivilegedInputs,
) -> PyResult<Observation> {
    let k = intrinsics_from_info(info)?;
    let step: usize = item(info, "info", "step")?
        .extract()
        .map_err(|_| PyValueError::new_err("info[\"step\"] must be a non-negative integer"))?;
    let dt_s: f64 = item(info, "info", "dt_s")?
        .extract()
        .map_err(|_| PyValueError::new_err("info[\"dt_s\"] must be a number"))?;
    // The full-precision copy in info, else the observation's float32 one.
    let executed = match f64_vector::<6>(info, "executed")? {
        Some(v) => v,
        None => {
            let any = item(obs, "obs", "executed")?;
            let v: Vec<f32> = any
                .cast::<PyArray1<f32>>()
                .map_err(|_| wrong("executed", "a float32 array of shape (6,)", &any))?
                .readonly()
                .as_array()
                .to_vec();
            let v: [f32; 6] = v
                .try_into()
                .map_err(|_| wrong("executed", "a float32 array of shape (6,)", &any))?;
            v.map(f64::from)
        }
    };
    let executed = (step > 0).then(|| Twist::from_array(executed));
    let empty_depth = || DepthImage {
        width: 0,
        height: 0,
        depth_m: Vec::new(),
        valid: Vec::new(),
    };
    let depth = if needs.depth {
        depth_image(obs, "depth", &k)?
    } else {
        empty_depth()
    };
    let goal_depth = if needs.depth && obs.contains("goal_depth")? {
        depth_image(obs, "goal_depth", &k)?
    } else {
        empty_depth()
    };
    let flow_to_goal = if needs.flow_to_goal {
        let flat = f32_plane(obs, "flow_to_goal", &k, 2)?;
        let valid = mask(obs, "flow_valid", &k)?;
        Some(FlowField {
            width: k.width,
            height: k.height,
            flow_px: flat.chunks_exact(2).map(|p| [p[0], p[1]]).collect(),
            valid,
        })
    } else {
        None
    };
    let world_from_camera = match (needs.pose, pose(info, "")?) {
        (_, Some(p)) => p,
        (false, None) => Isometry3::identity(),
        (true, None) => {
            return Err(missing(
                "info",
                "position_m",
                " (and `quaternion_wxyz`): this agent needs the camera pose, which a privileged environment reports",
            ));
        }
    };
    let world_from_goal = pose(info, "goal_")?.unwrap_or_else(Isometry3::identity);
    Ok(Observation {
        rgb: u8_image(obs, "rgb", &k)?,
        goal_rgb: Arc::new(u8_image(obs, "goal_rgb", &k)?),
        intrinsics: k,
        dt_s,
        step,
        executed,
        privileged: Privileged {
            depth,
            goal_depth: Arc::new(goal_depth),
            flow_to_goal,
            world_from_camera,
            world_from_goal,
        },
    })
}
