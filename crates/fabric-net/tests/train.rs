//! FabricNet end to end on a tiny generated dataset: the loss falls, a stopped run resumes
//! onto the same curve, weights round-trip, and bad inputs are refused clearly.

use fabric_data::{DatasetSpec, Plan, SamplerConfig, Shard, ViewSpec};
use fabric_net::checkpoint::load_meta;
use fabric_net::train::{train, Observer, TrainOptions};
use fabric_net::{NetConfig, NetError, Predictor};
use std::path::Path;

struct Quiet;
impl Observer for Quiet {}

fn tiny_dataset(dir: &Path, count: u64) {
    let views = ViewSpec {
        photo_size: 96,
        whole: fabric_data::dataset::ViewSize { size: 32, spp: 2 },
        crop: fabric_data::dataset::ViewSize { size: 32, spp: 1 },
    };
    let mut sampler = SamplerConfig::default();
    // Two patterns that differ a lot (plain and satin), so a few epochs can tell them apart.
    sampler.patterns = vec!["plain".into(), "satin".into()];
    sampler.density = fabric_data::sampler::Dist::Uniform(45.0, 90.0);
    let plan = Plan {
        dir: dir.to_path_buf(),
        spec: DatasetSpec::new(
            3,
            count,
            fabric_model::Scene::default_cylinder(),
            views,
            sampler,
        ),
        shard: Shard::ALL,
        limit: None,
    };
    let work = plan.prepare().unwrap();
    plan.run(&work, &|| {}).unwrap();
}

fn options(ds: &Path, out: &Path, epochs: usize) -> TrainOptions {
    TrainOptions {
        dataset: ds.to_path_buf(),
        output: out.to_path_buf(),
        epochs,
        batch: 16,
        lr: 3e-3,
        val_split: 0.25,
        seed: 7,
        resume: false,
        augment: true,
        config: NetConfig::tiny(),
        command_line: "test".into(),
        code_version: "test".into(),
        stop_after_steps: None,
        max_train: None,
        init: None,
    }
}

#[test]
fn trains_resumes_round_trips_and_refuses_bad_input() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = tmp.path().join("ds");
    tiny_dataset(&ds, 160);

    // A straight run: the validation loss falls.
    let a = tmp.path().join("a.safetensors");
    let meta = train(&options(&ds, &a, 4), &Quiet).unwrap();
    let h = &meta.history;
    assert_eq!(h.len(), 4);
    assert!(
        h[3].val_loss < h[0].val_loss * 0.95,
        "validation loss did not fall: {h:?}"
    );
    assert!(load_meta(&a).unwrap().history == *h);

    // The same run stopped mid-epoch, then resumed: the same loss curve.
    let b = tmp.path().join("b.safetensors");
    let mut stopped = options(&ds, &b, 4);
    stopped.stop_after_steps = Some(11);
    assert!(matches!(
        train(&stopped, &Quiet),
        Err(NetError::Stopped { .. })
    ));
    let mut resumed = options(&ds, &b, 4);
    resumed.resume = true;
    let hb = train(&resumed, &Quiet).unwrap().history;
    for (x, y) in h.iter().zip(&hb) {
        assert!(
            (x.val_loss - y.val_loss).abs() <= 1e-4 * x.val_loss,
            "{x:?} vs {y:?}"
        );
        assert!(
            (x.train_loss - y.train_loss).abs() <= 1e-4 * x.train_loss,
            "{x:?} vs {y:?}"
        );
    }

    // Save/load round trip: identical outputs.
    let p1 = Predictor::load(&a).unwrap();
    let p2 = Predictor::load(&a).unwrap();
    let view: Vec<f32> = (0..3 * 32 * 32).map(|i| (i % 97) as f32 / 97.0).collect();
    let c1 = p1.candidates(&view, &view).unwrap();
    let c2 = p2.candidates(&view, &view).unwrap();
    assert_eq!(c1.len(), 5);
    assert!(c1.windows(2).all(|w| w[0].probability >= w[1].probability));
    for (x, y) in c1.iter().zip(&c2) {
        assert_eq!(x.probability, y.probability);
        assert_eq!(x.params, y.params);
        assert!(x.params.validate().is_ok());
    }

    // Bad inputs, each with its own clear message.
    let missing = train(&options(&tmp.path().join("nope"), &a, 1), &Quiet)
        .unwrap_err()
        .to_string();
    assert!(missing.contains("is not a dataset"), "{missing}");
    let empty = tmp.path().join("empty");
    let plan = Plan {
        dir: empty.clone(),
        spec: DatasetSpec::new(
            1,
            4,
            fabric_model::Scene::default_cylinder(),
            ViewSpec::default(),
            SamplerConfig::default(),
        ),
        shard: Shard::ALL,
        limit: Some(0),
    };
    plan.prepare().unwrap();
    let e = train(&options(&empty, &a, 1), &Quiet)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no finished samples"), "{e}");
    let mut other = options(&ds, &tmp.path().join("c.safetensors"), 1);
    other.config.hidden = 48;
    train(&other, &Quiet).unwrap();
    // Weights of another architecture under a's metadata.
    let swapped = tmp.path().join("swapped.safetensors");
    std::fs::copy(tmp.path().join("c.safetensors"), &swapped).unwrap();
    std::fs::copy(tmp.path().join("a.json"), tmp.path().join("swapped.json")).unwrap();
    let e = Predictor::load(&swapped).err().unwrap().to_string();
    assert!(e.contains("another architecture"), "{e}");
    // Truncated and corrupt files.
    let bytes = std::fs::read(&a).unwrap();
    let cut = tmp.path().join("cut.safetensors");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    std::fs::copy(tmp.path().join("a.json"), tmp.path().join("cut.json")).unwrap();
    let e = Predictor::load(&cut).err().unwrap().to_string();
    assert!(e.contains("corrupt or truncated"), "{e}");
    let junk = tmp.path().join("junk.safetensors");
    std::fs::write(&junk, b"not weights at all").unwrap();
    assert!(Predictor::load(&junk)
        .err()
        .unwrap()
        .to_string()
        .contains("corrupt or truncated"));
    assert!(Predictor::load(&tmp.path().join("none.safetensors"))
        .err()
        .unwrap()
        .to_string()
        .contains("no such weights file"));
}
