"""Small PyTorch modules for every vln module contract (docs/models.md), their training on the
synthetic training data (docs/training.md) and the pieces the exporter needs.

  vlntrain.nn         attention and transformer blocks written for export (no nn.MultiheadAttention)
  vlntrain.models     one module per contract, the model files (stems), training sets, the exported
                      tree (one folder per agent variant), checkpoints
  vlntrain.data       shard readers (safetensors.numpy), preprocessing equal to src/models/preprocess.rs,
                      phrases, waypoint heatmap targets, node-feature composition
  vlntrain.fake_data  tiny shape-correct shards in the docs/training.md format (tests, --smoke)
  vlntrain.fake_vln   a stand-in for vln's data commands (tests of train_models.py all)
  vlntrain.train      the training stages (encoders, waypoints, fild_waypoints, planner)
  vlntrain.logs       jsonl loss logs, loss-curve PNGs, wall times

Nothing here downloads anything; the tokenizers are the synthetic world's (scripts/models_vocab.py).
"""
