//! Where the networks live: `cpu` (the default, every build) or `cuda[:N]`
//! (builds with the `cuda` cargo feature, which needs the CUDA toolkit).

use crate::{CoreError, Result};
use candle_core::Device;

/// Whether this build can run on a CUDA GPU.
pub const CUDA_BUILT: bool = cfg!(feature = "cuda");

/// The device a `--device` value names: `cpu`, `cuda` (GPU 0) or `cuda:N`.
/// A CUDA device in a build without the `cuda` feature, or one that cannot
/// be opened, is an error that says so and how to fix it.
pub fn parse_device(name: &str) -> Result<Device> {
    let ordinal = match name.trim() {
        "cpu" => return Ok(Device::Cpu),
        "cuda" => 0,
        other => match other.strip_prefix("cuda:").map(str::parse::<usize>) {
            Some(Ok(n)) => n,
            _ => {
                return Err(CoreError::Config(format!(
                    "--device `{name}`: expected cpu, cuda or cuda:N"
                )))
            }
        },
    };
    if !CUDA_BUILT {
        return Err(CoreError::Config(format!(
            "--device {name}: this build has no CUDA support; rebuild with \
             `cargo build --release --features cuda` (needs the CUDA toolkit) or use --device cpu"
        )));
    }
    Device::new_cuda(ordinal).map_err(|e| {
        CoreError::Config(format!(
            "--device {name}: cannot open CUDA GPU {ordinal}: {e}"
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_is_always_available_and_bad_names_are_refused() {
        assert!(matches!(parse_device("cpu").unwrap(), Device::Cpu));
        let err = parse_device("gpu").unwrap_err().to_string();
        assert!(
            err.contains("`gpu`") && err.contains("cpu, cuda or cuda:N"),
            "{err}"
        );
        let err = parse_device("cuda:x").unwrap_err().to_string();
        assert!(err.contains("cuda:N"), "{err}");
    }

    #[cfg(not(feature = "cuda"))]
    #[test]
    fn cuda_without_the_feature_names_the_rebuild() {
        for name in ["cuda", "cuda:1"] {
            let err = parse_device(name).unwrap_err().to_string();
            assert!(err.contains("--features cuda"), "{err}");
        }
    }
}
