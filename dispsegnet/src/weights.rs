//! A trained network from a file: a checkpoint written by `train`, or a
//! PyTorch `state_dict` saved with safetensors (f32 or f64, cast as needed).

use std::path::Path;

use anyhow::{bail, Result};
use layers::checkpoint::Checkpoint;

use crate::model::{DispSegNet, ModelConfig, Preset};
use crate::train::checkpoints::{saved_run, PRESET_KEY};

/// Load `path` into a new network. The preset comes from the checkpoint's
/// metadata where `train` wrote it, else from `preset`, else from the
/// stem's width; a
/// file whose tensors don't fit it is refused, naming every mismatch.
pub fn load_model(path: &Path, preset: Option<Preset>) -> Result<DispSegNet> {
    let ckpt = Checkpoint::read(path)?;
    let meta = ckpt.metadata();
    let stored: Option<Preset> = match meta.get(PRESET_KEY) {
        Some(p) => Some(
            p.parse()
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?,
        ),
        None => None,
    };
    if let (Some(s), Some(p)) = (stored, preset) {
        if s != p {
            bail!(
                "{}: checkpoint of preset '{s}', not '{p}' (--preset)",
                path.display()
            );
        }
    }
    // A PyTorch state_dict carries no metadata: its stem's width tells.
    // (Any rank: a damaged file's tensor may have none.)
    let guessed = ckpt.tensor("trunk.stem.conv.weight").and_then(|w| {
        let width = *w.shape().first()?;
        [Preset::Tiny, Preset::Paper]
            .into_iter()
            .find(|p| ModelConfig::preset(*p).width == width)
    });
    let preset = stored.or(preset).or(guessed).unwrap_or(Preset::Tiny);
    // The run's settings give its network (a run trained without the
    // refinement stage has no `refine.*` tensors); without them, the
    // tensors tell.
    let saved = saved_run(&meta)
        .map_err(|why| anyhow::anyhow!("{}: its settings cannot be read: {why}", path.display()))?;
    let config: ModelConfig = match saved {
        Some(run) => run.config.model_config(),
        None => {
            let mut c = ModelConfig::preset(preset);
            c.refine = ckpt.names().any(|n| n.starts_with("refine."));
            c
        }
    };
    let model =
        DispSegNet::new(config, 0).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    ckpt.load_module(&model, true)?;
    Ok(model)
}

/// Copy the weights and batch-norm statistics of `path` (a `train`
/// checkpoint, whose optimiser state is left out, or a PyTorch state_dict)
/// into `model`, a network of `preset`: the start of a fine-tune. A file
/// of another preset, or whose tensors do not fit the network (another
/// network, or a run with another set of modules), is refused, naming the
/// tensors that do not fit.
pub fn init_from(path: &Path, model: &DispSegNet, preset: Preset) -> Result<()> {
    let ckpt = Checkpoint::read(path)?;
    if let Some(p) = ckpt.metadata().get(PRESET_KEY) {
        if *p != preset.to_string() {
            bail!(
                "init {} (train --init): checkpoint of preset '{p}', but this run's preset is '{preset}' (train --preset)",
                path.display()
            );
        }
    }
    ckpt.load_module(model, true)
        .map_err(|e| anyhow::anyhow!("init (train --init): {e}"))
}
