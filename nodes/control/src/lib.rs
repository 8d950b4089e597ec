//! # daji-control: what runs on the robot at 50 Hz
//!
//! A state comes in, a joint command goes out, every 20 ms: DAJI-Act ([`act`]: E_prop + AdaLN
//! diffusion MLP, DDIM, the safety layer, the hot standby), onnx walking policies ([`policy`]),
//! the stiff posture hold ([`posture`]), and what they share — the observation ([`obs`]), the
//! intent buffer ([`intent`]), the noise schedule ([`ddim`]), the inference kernels and weight
//! files ([`nn`], [`model_file`]) and URDF kinematics ([`kinematics`]).
//!
//! May depend on: `daji-msgs`, `daji-runtime`, maths and file-format crates, ONNX Runtime.
//! Never on training (candle), tokenizers, MuJoCo, DDS or MCAP: a robot running only this
//! room's nodes links none of them (`cargo tree -p daji-control` shows it).

pub mod act;
pub mod controller;
pub mod ddim;
pub mod intent;
pub mod kinematics;
pub mod model_file;
pub mod nn;
pub mod obs;
pub mod policy;
pub mod posture;
