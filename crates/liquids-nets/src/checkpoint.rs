//! Weights in and out of a network by parameter path, and safetensors checkpoints with the
//! names and layouts of `torch_nets.py` plus our metadata (`liquids.kind`, `.channels`,
//! `.layers`, `.window`).

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor, TensorData};

use crate::model::{ModelKind, Net, NetConfig};
use crate::weights::{self, Named, Weights};
use crate::{Error, Result};

/// The dotted parameter path while walking a module (`trunk.convs.0.weight`).
#[derive(Default)]
struct ParamPath(Vec<String>);

impl ParamPath {
    fn enter(&mut self, name: &str, container_type: &str) {
        // The enum variant (`Net::Cnn`) is not part of the reference's names.
        if !container_type.starts_with("Enum:") {
            self.0.push(name.to_string());
        }
    }
    fn exit(&mut self, container_type: &str) {
        if !container_type.starts_with("Enum:") {
            self.0.pop();
        }
    }
    fn name(&self) -> String {
        self.0.join(".")
    }
}

#[derive(Default)]
struct Dump {
    path: ParamPath,
    out: Weights,
}

impl ModuleVisitor for Dump {
    fn enter_module(&mut self, name: &str, container_type: &str) {
        self.path.enter(name, container_type);
    }
    fn exit_module(&mut self, _name: &str, container_type: &str) {
        self.path.exit(container_type);
    }
    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
        let t = p.val();
        let values = t
            .to_data()
            .convert::<f32>()
            .try_to_vec::<f32>()
            .unwrap_or_default();
        self.out.insert(
            self.path.name(),
            Named {
                shape: t.dims().to_vec(),
                values,
            },
        );
    }
}

struct Load<'a> {
    path: ParamPath,
    w: &'a Weights,
}

impl ModuleMapper for Load<'_> {
    fn enter_module(&mut self, name: &str, container_type: &str) {
        self.path.enter(name, container_type);
    }
    fn exit_module(&mut self, _name: &str, container_type: &str) {
        self.path.exit(container_type);
    }
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let Some(t) = self.w.get(&self.path.name()) else {
            return param;
        };
        let require_grad = param.is_require_grad();
        let device = param.device();
        let shape: [usize; D] = match t.shape.clone().try_into() {
            Ok(s) => s,
            Err(_) => return param,
        };
        param
            .map(|_| Tensor::from_data(TensorData::new(t.values.clone(), shape), &device))
            .set_require_grad(require_grad)
    }
}

/// Every parameter of `net`, by the reference's names.
pub fn weights_of(net: &Net) -> Weights {
    let mut d = Dump::default();
    net.visit(&mut d);
    d.out
}

/// The parameter names and shapes a network of `cfg` has.
pub fn expected_shapes(cfg: &NetConfig) -> BTreeMap<String, Vec<usize>> {
    let net = init_locked(cfg, &burn::tensor::Device::flex(), None);
    weights_of(&net)
        .into_iter()
        .map(|(k, v)| (k, v.shape))
        .collect()
}

/// `net` with the values of `w` (checked against its names and shapes first; `path` names
/// the source in errors). Parameter identities are kept, so an optimizer state still fits.
pub fn load_weights(net: Net, w: &Weights, path: &Path) -> Result<Net> {
    let expected: BTreeMap<String, Vec<usize>> = weights_of(&net)
        .into_iter()
        .map(|(k, v)| (k, v.shape))
        .collect();
    weights::check(path, w, &expected)?;
    Ok(net.map(&mut Load {
        path: ParamPath::default(),
        w,
    }))
}

/// Our metadata for a network.
pub fn metadata(cfg: &NetConfig) -> HashMap<String, String> {
    HashMap::from([
        ("liquids.kind".to_string(), cfg.kind.name().to_string()),
        ("liquids.channels".to_string(), cfg.channels.to_string()),
        ("liquids.layers".to_string(), cfg.layers.to_string()),
        ("liquids.window".to_string(), cfg.window.to_string()),
        (
            "liquids.code_version".to_string(),
            crate::CODE_VERSION.to_string(),
        ),
    ])
}

/// Saves `net` as a safetensors checkpoint.
pub fn save(net: &Net, path: &Path) -> Result<()> {
    weights::write(path, &weights_of(net), metadata(&net.config()))
}

/// The configuration of a checkpoint: from our metadata, or, for a file `torch_nets.py
/// export` wrote, inferred from the tensor shapes (`kind` must then be given).
pub fn config_of(
    path: &Path,
    w: &Weights,
    meta: &HashMap<String, String>,
    kind: Option<ModelKind>,
) -> Result<NetConfig> {
    let bad = |what: String| Error::Format {
        path: path.to_path_buf(),
        what,
    };
    let num = |k: &str| -> Result<Option<usize>> {
        meta.get(k)
            .map(|v| {
                v.parse()
                    .map_err(|_| bad(format!("metadata {k} = '{v}' is not a number")))
            })
            .transpose()
    };
    let meta_kind = meta
        .get("liquids.kind")
        .map(|k| k.parse::<ModelKind>().map_err(|e| bad(e.to_string())))
        .transpose()?;
    let kind = match (meta_kind, kind) {
        (Some(m), Some(k)) if m != k => {
            return Err(Error::Config(format!(
                "{} holds a {m} network, not a {k}",
                path.display()
            )))
        }
        (Some(m), _) => m,
        (None, Some(k)) => k,
        (None, None) => {
            // The LSTM has gates; the MF-CNN's fc1 takes a multiple of 32 channels > 32.
            if w.contains_key("gates.weight") {
                ModelKind::Lstm
            } else if w
                .get("fc1.weight")
                .is_some_and(|t| t.shape.get(1).is_some_and(|&c| c > crate::model::FEATURES))
            {
                ModelKind::MfCnn
            } else {
                ModelKind::Cnn
            }
        }
    };
    let layers = num("liquids.layers")?.unwrap_or_else(|| {
        (0..)
            .take_while(|i| w.contains_key(&format!("trunk.convs.{i}.weight")))
            .count()
    });
    let channels = match num("liquids.channels")? {
        Some(c) => c,
        None => w
            .get("trunk.convs.0.weight")
            .and_then(|t| t.shape.get(1).copied())
            .ok_or_else(|| bad("no trunk.convs.0.weight".into()))?,
    };
    let window = match num("liquids.window")? {
        Some(v) => v,
        None if kind == ModelKind::MfCnn => w
            .get("fc1.weight")
            .and_then(|t| t.shape.get(1))
            .map(|c| c / crate::model::FEATURES)
            .ok_or_else(|| bad("no fc1.weight".into()))?,
        None => NetConfig::default().window,
    };
    let cfg = NetConfig {
        kind,
        channels,
        layers,
        window,
    };
    cfg.validate()?;
    Ok(cfg)
}

/// Loads a checkpoint (ours or one `torch_nets.py export` wrote) onto `device`. `want`, when
/// given, must agree with the file (kind, and window for the MF-CNN).
pub fn load(
    path: &Path,
    want: Option<&NetConfig>,
    kind: Option<ModelKind>,
    device: &burn::tensor::Device,
) -> Result<Net> {
    let (w, meta) = weights::read(path)?;
    let cfg = config_of(path, &w, &meta, kind.or(want.map(|c| c.kind)))?;
    if let Some(want) = want {
        if want != &cfg {
            return Err(Error::Config(format!(
                "{} holds {} (channels {}, layers {}, window {}), the configuration asks for {} (channels {}, layers {}, window {})",
                path.display(),
                cfg.kind,
                cfg.channels,
                cfg.layers,
                cfg.window,
                want.kind,
                want.channels,
                want.layers,
                want.window
            )));
        }
    }
    load_weights(init_locked(&cfg, device, None), &w, path)
}
/// Held while a run seeds burn's process-wide generator and draws its initial weights, and
/// while anything else draws from it (a network built only to be overwritten by loaded
/// weights), so no draw lands between a run's seeding and its weights.
pub(crate) static INIT_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// A network of `cfg` on `device`, its weights drawn from burn's generator (seeded with
/// `seed` first, if given) under [`INIT_LOCK`]. burn's generator is one per process, so two
/// runs in one process (tests run in parallel) would otherwise interleave their draws and get
/// weights that depend on timing.
///
/// The weights are always drawn on the CPU (`flex`) and then moved to `device`: each burn
/// backend has its own generator, and a seed must give the same network on every device.
pub(crate) fn init_locked(cfg: &NetConfig, device: &Device, seed: Option<u64>) -> Net {
    let _held = INIT_LOCK.lock().unwrap_or_else(|p| p.into_inner());
    let cpu = Device::flex();
    if device.clone().without_autodiff() == cpu {
        if let Some(s) = seed {
            device.seed(s);
        }
        return cfg.init(device);
    }
    if let Some(s) = seed {
        cpu.seed(s);
    }
    let drawn = weights_of(&cfg.init(&cpu));
    // Re-created on `device` from the values (a module moved across backends would leave
    // autodiff's tracking behind).
    load_weights(cfg.init(device), &drawn, Path::new("(initial weights)"))
        .expect("a network's own weights fit a network of its configuration")
}
