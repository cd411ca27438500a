#!/usr/bin/env python3
"""Tests of the training code (scripts/vlntrain) on fake shards, and the whole chain.

    .venv-torch/bin/python scripts/test_vlntrain.py [-v] [-k PATTERN]

The last test runs `train_models.py all --smoke`: every stage (and a DAgger round) for a few
steps on fake shards, the export of the whole model tree through export_checkpoints.py and
`vln models check` on every variant folder (about a minute on the 2-core machine).
"""
import os
import shutil
import subprocess
import sys
import tempfile
import unittest
from pathlib import Path

import numpy as np
import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from vlntrain import data as D  # noqa: E402
from vlntrain import fake_data as FD  # noqa: E402
from vlntrain import models as M  # noqa: E402
from vlntrain import train as TR  # noqa: E402


class HeatmapRows(unittest.TestCase):
    """wp_target rows run clockwise from straight ahead; the contract's raw rows are view*10 + k
    from 15 degrees left of each view's centre, and vln rolls raw -> rolled by 5 rows."""

    def test_roll_matches_waypoints_rs(self):
        # waypoints.rs roll_puts_straight_ahead_in_row_zero: raw row 5 (view 0, bin 5) -> row 0,
        # raw row 4 (3 degrees left of straight ahead) -> row 119
        raw = np.zeros((120, 12), np.float32)
        raw[5, 3], raw[4, 0] = 1.0, 2.0
        r = D.rolled_from_raw(raw)
        self.assertEqual(r[0, 3], 1.0)
        self.assertEqual(r[119, 0], 2.0)

    def test_targets_map_to_raw_rows_and_back(self):
        t = np.zeros((2, 120, 12), np.uint8)
        t[0, 0, 7] = 1      # straight ahead -> raw row 5 (view 0, bin 5)
        t[0, 119, 2] = 1    # 3 degrees left of ahead -> raw row 4 (view 0, bin 4)
        t[1, 30, 0] = 1     # 90 degrees right (clockwise view 3's centre) -> raw row 35 = view 3, bin 5
        raw = D.raw_from_rolled(t)
        self.assertEqual(raw[0, 5, 7], 1)
        self.assertEqual(raw[0, 4, 2], 1)
        self.assertEqual(raw[1, 35, 0], 1)
        self.assertEqual(int(raw.sum()), 3)
        np.testing.assert_array_equal(D.rolled_from_raw(raw), t)
        # the view of a raw row is row // 10; the clockwise view of a rolled row (a + 5) // 10 mod 12
        for a in range(120):
            r = (a + 5) % 120
            self.assertEqual(r // 10, ((a + 5) // 10) % 12)

    def test_peaks_port(self):
        raw = np.zeros((120, 12), np.float32)
        raw[5, 7] = 20.0  # waypoints.rs softmax_then_nms_from_raw_logits
        self.assertIn((0, 7), D.peaks(raw))
        m = np.full((120, 12), 0.0001, np.float32)  # peak_in_a_padding_row_costs_a_pick_and_is_dropped
        for a, d, v in [(119, 5, 0.5), (2, 5, 0.3), (60, 2, 0.2), (90, 2, 0.1), (30, 2, 0.05)]:
            m[a, d] = v
        self.assertEqual(D.peaks_from_probs(m), [(30, 2), (60, 2), (90, 2), (119, 5)])

    def test_gaussian_targets_peak_at_the_ground_truth(self):
        t = np.zeros((1, 120, 12), np.uint8)
        t[0, 0, 3] = 1
        h = D.gaussian_heatmap(t)
        self.assertEqual(h[0, 0, 3], 1.0)
        self.assertAlmostEqual(h[0, 119, 3], h[0, 1, 3], places=6)  # circular in angle
        self.assertLess(h[0, 0, 5], h[0, 0, 4])


class Preprocessing(unittest.TestCase):
    def test_as_preprocess_rs(self):
        x = D.clip_normalise(np.full((1, 4, 4, 3), 255, np.uint8))
        self.assertEqual(x.shape, (1, 3, 4, 4))
        self.assertAlmostEqual(float(x[0, 1, 0, 0]), (1 - 0.4578275) / 0.26130258, places=5)
        d = D.depth_normalise(np.array([[0, 5000, 12000, 10000]], np.uint16))
        np.testing.assert_allclose(d[0, :, 0], [0.0, 0.5, 1.0, 1.0])


class Shards(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = Path(tempfile.mkdtemp())
        FD.write_all(cls.tmp, seed=3)

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp)

    def test_fakes_pass_the_format_checks(self):
        for p in D.views_shards(self.tmp):
            D.validate_views(*D.read_shard(p), p)
        for p in D.waypoint_shards(self.tmp):
            D.validate_waypoints(*D.read_shard(p), p)
        by = D.step_shards(self.tmp)
        self.assertEqual(set(by), {"r2r-ce-train", "rxr-ce-train", "r2r-ce-bundledtrain", "r2r-ce-val_seen", "r2r-ce-val_unseen"})
        self.assertEqual(sorted(by["r2r-ce-train"]), [0, 1])
        for d, rounds in by.items():
            for ps in rounds.values():
                for p in ps:
                    D.StepShard(p)

    def test_shard_names_as_vln_writes_them(self):
        """`vln train-data steps --prefix r2r-ce-train-0` writes r2r-ce-train-0-NNNN.safetensors;
        the older <dataset>-<round>-shard-NNNN form is read too."""
        for name, want in (("r2r-ce-train-0-0003.safetensors", ("r2r-ce-train", "0", "0003")),
                           ("rxr-ce-train-12-shard-0000.safetensors", ("rxr-ce-train", "12", "0000")),
                           ("r2r-ce-val_seen-1-0000.safetensors", ("r2r-ce-val_seen", "1", "0000"))):
            m = D.STEP_FILE.match(name)
            self.assertEqual((m["dataset"], m["round"], m["shard"]), want, name)
        self.assertEqual([p.name for p in D.views_shards(self.tmp)], ["bundled-0000.safetensors", "train-0000.safetensors"])

    def test_round0_step_shards_carry_the_fild_waypoint_inputs(self):
        by = D.step_shards(self.tmp)
        p0 = by["r2r-ce-train"][0][0]
        arr = D.read_step_waypoints(p0)
        S = D.StepShard(p0).S
        self.assertEqual(arr["depth_features"].shape, (S, 12, 128, 4, 4))
        self.assertEqual(arr["rgb_dino"].shape, (S, 12, 768))
        self.assertEqual(arr["landmark"].shape, (S, 12, 512))
        self.assertEqual(arr["wp_target"].shape, (S, 120, 12))
        self.assertNotIn("wp_depth", D.StepShard(p0).a)  # the planners never load them
        with self.assertRaises(D.DataError):  # a DAgger round is recorded without them
            D.read_step_waypoints(by["r2r-ce-train"][1][0])

    def test_a_broken_composition_is_refused(self):
        p = D.step_shards(self.tmp)["r2r-ce-train"][0][0]
        a, meta = D.read_shard(p)
        bad = dict(a)
        bad["comp_step"] = a["comp_step"].copy()
        last = bad["comp_step"].shape[0] - 1
        bad["comp_step"][last] = a["comp_step"].max() + 5  # a later step
        with self.assertRaises(D.DataError):
            D.validate_steps(bad, meta, p)
        bad = dict(a)
        bad["label"] = a["label"].copy()
        bad["label"][0] = 1  # the current node (visited)
        with self.assertRaises(D.DataError):
            D.validate_steps(bad, meta, p)

    def test_batches_compose_node_features_as_etpnav(self):
        """Every entry's feature from make_batch equals the sum written out from the raw arrays:
        visited node = mean of its step's tokens, ghost = mean of the candidate tokens that saw it;
        MV-Topo / FILD-Nav: visited node = mean of the step's 12 views, ghost = its tokens' views."""
        sh = D.StepShard(D.step_shards(self.tmp)["r2r-ce-train"][0][0])
        data = D.StepData([sh])
        eps = data.batches(np.random.default_rng(0), 10 ** 6, shuffle=False)[0][:3]
        b = D.make_batch(data, eps, 0, ("tokens", "views", "landmark"))
        S, N, L = b["S"], b["N"], b["L"]
        tok = np.arange(S * L, dtype=np.float64)[:, None]  # token id as its "feature"
        got = np.zeros((S * N, 1))
        np.add.at(got, b["comp"][0], tok[b["comp"][1]] * b["comp"][2][:, None])
        view = np.arange(S * 12, dtype=np.float64)[:, None]
        vgot = np.zeros((S * N, 1))
        np.add.at(vgot, b["vcomp"][0], view[b["vcomp"][1]] * b["vcomp"][2][:, None])
        a = sh.a
        steps = [s for _, e in eps for s in range(sh.first[e], sh.first[e] + sh.nsteps[e])]
        local = {s: i for i, s in enumerate(steps)}
        for s in steps:
            for e in range(1, int(a["n_entries"][s])):
                rows = [k for k in range(a["comp_offsets"][s], a["comp_offsets"][s + 1]) if a["comp_entry"][k] == e]
                want = sum(a["comp_weight"][k] * (local[a["comp_step"][k]] * L + a["comp_tok"][k]) for k in rows)
                self.assertAlmostEqual(got[local[s] * N + e, 0], want, places=3)
                if a["gmap_visited"][s, e]:
                    src = local[a["comp_step"][rows[0]]]
                    vwant = np.mean([src * 12 + j for j in range(12)])
                else:
                    vwant = sum(a["comp_weight"][k] * (local[a["comp_step"][k]] * 12 + a["tok_view"][a["comp_step"][k], a["comp_tok"][k]])
                                for k in rows)
                self.assertAlmostEqual(vgot[local[s] * N + e, 0], vwant, places=3)
            self.assertEqual(got[local[s] * N, 0], 0.0)  # the stop entry
        # MV-Topo nav types: 1 where a candidate token shows the view
        for s in steps:
            want = np.full(12, 2)
            for t in range(int(a["tok_len"][s])):
                if a["tok_type"][s, t] == 1:
                    want[a["tok_view"][s, t]] = 1
            np.testing.assert_array_equal(b["view_nav"][local[s]], want)


class Modules(unittest.TestCase):
    def test_planners_mask_exactly(self):
        torch.manual_seed(0)
        for stem in ("planner", "fild_planner"):
            m = M.build(stem, M.arch_for(stem, "tiny")).eval()
            B, T, N = 2, 5, 6
            masks = torch.tensor([[1] * 6, [1, 1, 1, 1, 0, 0]])
            visited = torch.tensor([[0, 1, 0, 1, 0, 0], [0, 1, 1, 0, 0, 0]])
            args = [torch.randn(B, T, 768), torch.ones(B, T, dtype=torch.int64), torch.randint(0, 200, (B, N)),
                    torch.randn(B, N, 768), torch.randn(B, N, 7), masks, visited, torch.rand(B, N, N)]
            if stem == "fild_planner":
                args.append(torch.randn(B, N, 512))
            lg = m(*args)
            bad = (visited == 1) | (masks == 0)
            self.assertTrue(torch.all(torch.isneginf(lg[bad])))
            self.assertTrue(torch.all(torch.isfinite(lg[~bad])))

    def test_every_module_runs_its_contract(self):
        import export_checkpoints as E
        for stem in M.STEMS:
            m = M.build(stem, M.arch_for(stem, "tiny")).eval()
            contract = M.STEMS[stem][0]
            make = E.vln_inputs(stem, m, M.arch_for(stem, "tiny"), M.tokenizer_json(M.STEMS[stem][3])[0] if M.STEMS[stem][3] else None)
            case = make(E.SIZES[0])
            with torch.no_grad():
                out = m(*case)
            out = out if isinstance(out, tuple) else (out,)
            specs = E.CONTRACTS[contract][1]
            self.assertEqual(len(out), len(specs), stem)
            for o, (name, _, dims) in zip(out, specs):
                self.assertEqual(o.dim(), len(dims), f"{stem} {name}")
                for got, want in zip(o.shape, dims):
                    if isinstance(want, int):
                        self.assertEqual(got, want, f"{stem} {name}")

    def test_clip_text_is_the_same_on_cut_ids(self):
        texts = TR.ClipTexts()
        m = M.build("clip_text", M.arch_for("clip_text", "tiny")).eval()
        w = ["red sofa", "walk past the red sofa and stop at the tv stand in the living room"]
        with torch.no_grad():
            d = (m(texts.ids(w)) - m(texts.ids(w, full=True))).abs().max().item()
        self.assertLess(d, 1e-5)

    def test_fusions_are_exact_on_pooled_maps(self):
        """Every fusion variant depends on the semantic map only through its max (late-max,
        early-max) or average (late-avg) pool and on the depth map through its average, so the
        step shards' pooled features (1 x 1 maps) give exactly what vln's full maps give."""
        torch.manual_seed(1)
        rgb, d, s = torch.randn(3, 512), torch.rand(3, 128, 4, 4), torch.relu(torch.randn(3, 64, 14, 14))
        for stem in M.MVTOPO_FUSIONS:
            m = M.build(stem, M.arch_for(stem, "tiny")).eval()
            pool = (lambda x: x.mean((2, 3), keepdim=True)) if m.pool == "avg" else (lambda x: x.amax((2, 3), keepdim=True))
            args = (rgb, d) + (() if m.fusion == "none" else (s,))
            pooled = (rgb, d.mean((2, 3), keepdim=True)) + (() if m.fusion == "none" else (pool(s),))
            with torch.no_grad():
                self.assertLess((m(*args) - m(*pooled)).abs().max().item(), 1e-5, stem)

    def test_early_fusion_encodes_the_concatenation_jointly(self):
        m = M.build("mvtopo_fusion_early", M.arch_for("mvtopo_fusion_early", "tiny")).eval()
        self.assertEqual(m.enc.in_features, 128 + 512 + 64)
        self.assertFalse(hasattr(m, "sem") or hasattr(m, "rgb"))  # no per-modality encoders
        late = M.build("mvtopo_fusion", M.arch_for("mvtopo_fusion", "tiny"))
        self.assertTrue(hasattr(late, "sem") and hasattr(late, "rgb") and hasattr(late, "depth"))


class UntrainedModules(unittest.TestCase):
    """models.UNTRAINED (OVL-MAP's and monoVLN's modules): defined and exported, never trained."""

    def test_outside_the_trained_sets_and_tree(self):
        self.assertEqual(set(M.UNTRAINED) & {s for v in M.SETS.values() for s in v}, set())
        self.assertEqual(set(M.UNTRAINED) & {s for v in M.FOLDERS.values() for s in v}, set())
        self.assertNotIn(M.UNTRAINED_SET, M.SETS)
        self.assertNotIn(M.UNTRAINED_SET, M.FOLDERS)
        import export_checkpoints as E
        self.assertEqual({M.STEMS[s][0] for s in M.UNTRAINED} | {M.STEMS[s][0] for v in M.SETS.values() for s in v},
                         set(E.CONTRACTS))  # every contract has a module

    def test_recurrent_cells_are_pytorchs(self):
        torch.manual_seed(0)
        x, h, c = torch.randn(3, 10), torch.randn(3, 6), torch.randn(3, 6)
        ours, ref = M.LSTMCell(10, 6), torch.nn.LSTMCell(10, 6)
        with torch.no_grad():
            ref.weight_ih.copy_(ours.ih.weight)
            ref.bias_ih.copy_(ours.ih.bias)
            ref.weight_hh.copy_(ours.hh.weight)
            ref.bias_hh.zero_()
            for a, b in zip(ours(x, h, c), ref(x, (h, c))):
                self.assertLess((a - b).abs().max().item(), 1e-6)
        ours, ref = M.GRUCell(10, 6), torch.nn.GRUCell(10, 6)
        with torch.no_grad():
            ref.weight_ih.copy_(ours.ih.weight)
            ref.bias_ih.copy_(ours.ih.bias)
            ref.weight_hh.copy_(ours.hh.weight)
            ref.bias_hh.copy_(ours.hh.bias)
            self.assertLess((ours(x, h) - ref(x, h)).abs().max().item(), 1e-6)

    def test_masked_view_tokens_are_zero(self):
        """mono_view_encoder: a masked token's patch content does not reach the output."""
        m = M.build("mono_view_encoder", M.arch_for("mono_view_encoder", "tiny")).eval()
        x = torch.randn(2, 256, 32, 32)
        mask = torch.zeros(2, 64)
        mask[:, 9] = 1.0  # token 9 = patch (1, 1): rows 4-7, columns 4-7
        y = x.clone()
        y[:, :, 4:8, 4:8] = torch.randn(2, 256, 4, 4)
        with torch.no_grad():
            self.assertLess((m(x, mask) - m(y, mask)).abs().max().item(), 1e-6)
            self.assertGreater((m(x, mask * 0) - m(y, mask * 0)).abs().max().item(), 1e-4)

    def test_batchnorm_folds(self):
        from vlntrain.nn import fold_batchnorm
        import copy
        for stem in ("mobilesam_image", "mono_bev_waypoint"):
            m = M.build(stem, M.arch_for(stem, "tiny")).eval()
            fold_batchnorm(copy.deepcopy(m))  # raises on a BatchNorm not after a conv


class Float16Export(unittest.TestCase):
    def test_folded_and_rounded_modules_compute_the_same(self):
        from vlntrain.nn import fold_batchnorm, round_to_float16
        import copy
        torch.manual_seed(0)
        m = M.build("depth_encoder", M.arch_for("depth_encoder", "tiny"))
        for bn in (x for x in m.modules() if isinstance(x, torch.nn.BatchNorm2d)):  # off the defaults
            bn.running_mean.uniform_(-0.2, 0.2)
            bn.running_var.uniform_(0.5, 2.0)
            bn.weight.data.uniform_(0.5, 1.5)
            bn.bias.data.uniform_(-0.2, 0.2)
        m.eval()
        x = torch.rand(2, 256, 256, 1)
        f = fold_batchnorm(copy.deepcopy(m))
        self.assertFalse(any(isinstance(y, torch.nn.BatchNorm2d) for y in f.modules()))
        with torch.no_grad():
            self.assertLess((m(x) - f(x)).abs().max().item(), 1e-5)
            r = round_to_float16(copy.deepcopy(f))
            for p in r.parameters():
                self.assertTrue(torch.equal(p, p.half().float()))
            self.assertLess((r(x) - f(x)).abs().max().item(), 5e-2)

    def test_weights_to_float16_casts_and_refuses_derived_constants(self):
        import onnx
        import export_checkpoints as E
        from onnx import helper, numpy_helper, TensorProto
        w = np.float16(np.random.default_rng(0).normal(size=(64, 32))).astype(np.float32)
        b = np.zeros(32, np.float32)

        def model(weights):
            g = helper.make_graph([helper.make_node("MatMul", ["x", "w"], ["y0"]), helper.make_node("Add", ["y0", "b"], ["y"])],
                                  "g", [helper.make_tensor_value_info("x", TensorProto.FLOAT, ["N", 64])],
                                  [helper.make_tensor_value_info("y", TensorProto.FLOAT, ["N", 32])],
                                  [numpy_helper.from_array(weights, "w"), numpy_helper.from_array(b, "b")])
            return helper.make_model(g, opset_imports=[helper.make_opsetid("", 18)])
        m = model(w)
        n, v, left = E.weights_to_float16(m)
        self.assertEqual((n, v, left), (1, 64 * 32, 32))
        types = {i.name: i.data_type for i in m.graph.initializer}
        self.assertEqual(types, {"w__fp16": TensorProto.FLOAT16, "b": TensorProto.FLOAT})
        self.assertEqual(m.graph.node[0].op_type, "Cast")
        onnx.checker.check_model(m)
        import onnxruntime as ort
        x = np.random.default_rng(1).normal(size=(3, 64)).astype(np.float32)
        y = ort.InferenceSession(m.SerializeToString(), providers=["CPUExecutionProvider"]).run(None, {"x": x})[0]
        np.testing.assert_allclose(y, x @ w + b, rtol=1e-5, atol=1e-5)
        with self.assertRaises(E.ExportRefused):  # a weight that is not a float16 value
            E.weights_to_float16(model(w + np.float32(1e-4)))


class RecoverCheckpoints(unittest.TestCase):
    """scripts/recover_checkpoints.py: an exported planner set back to checkpoints."""

    @classmethod
    def setUpClass(cls):
        cls.tmp = Path(tempfile.mkdtemp(prefix="vln-recover-"))
        cls.stems = M.PLANNER_SETS["etpnav"]
        cls.orig = {}
        torch.manual_seed(3)
        for stem in cls.stems:
            arch = M.arch_for(stem, "tiny")
            m = M.build(stem, arch)
            with torch.no_grad():  # off the initialisation: LayerNorm weights and biases differ per layer
                for prm in m.parameters():
                    prm.add_(0.05 * torch.randn_like(prm))
            M.save_ckpt(cls.tmp / "ckpt/etpnav" / f"{stem}.pt", stem, arch, m, {"test": "recover"})
            cls.orig[stem] = (arch, m)
        p = cls.export(cls.tmp / "ckpt", cls.tmp / "tree")
        assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp, ignore_errors=True)

    @classmethod
    def export(cls, ckpt, tree, *extra):
        """export_checkpoints.py vln of the ETPNav planner set in `ckpt` into `tree`."""
        return subprocess.run([sys.executable, str(HERE / "export_checkpoints.py"), "vln", "--ckpt", str(ckpt), "--out", str(tree),
                               *extra, "--only", *[f"etpnav/{s}" for s in cls.stems]], capture_output=True, text=True)

    def recover(self, tree, out):
        return subprocess.run([sys.executable, str(HERE / "recover_checkpoints.py"), "--tree", str(tree), "--out", str(out),
                               "--sets", "etpnav"], capture_output=True, text=True)

    def test_recovered_checkpoints_hold_the_exported_weights(self):
        from vlntrain.nn import round_to_float16
        import copy
        p = self.recover(self.tmp / "tree", self.tmp / "rec")
        self.assertEqual(p.returncode, 0, p.stdout[-3000:] + p.stderr[-3000:])
        for stem in self.stems:
            arch, m = self.orig[stem]
            got, ck = M.load_ckpt(self.tmp / "rec/etpnav" / f"{stem}.pt")
            self.assertEqual(ck["arch"], arch, stem)
            self.assertEqual(ck["meta"]["test"], "recover", stem)  # the exported vln.trained comes back
            want = round_to_float16(copy.deepcopy(m)).state_dict()
            for k, v in want.items():  # load_ckpt is the warm start's loader (strict)
                self.assertTrue(torch.equal(got.state_dict()[k], v), f"{stem}: {k}")
        self.assertIn("byte for byte", p.stdout)

    def test_equal_parameters_the_exporter_merged_come_back_under_every_name(self):
        # two LayerNorm biases with the same values: the exporter keeps one and passes it on by Identity
        import copy
        import onnx
        stem = "panorama_encoder"
        arch, m = self.orig[stem]
        m2 = copy.deepcopy(m)
        with torch.no_grad():
            m2.depth_ln.bias.copy_(m2.rgb_ln.bias)
        tmp = self.tmp / "merged"
        M.save_ckpt(tmp / "ckpt/etpnav" / f"{stem}.pt", stem, arch, m2)
        for s in self.stems:
            if s != stem:
                shutil.copy(self.tmp / "ckpt/etpnav" / f"{s}.pt", tmp / "ckpt/etpnav" / f"{s}.pt")
        p = self.export(tmp / "ckpt", tmp / "tree")
        self.assertEqual(p.returncode, 0, p.stderr[-3000:])
        g = onnx.load(str(tmp / "tree/etpnav" / f"{stem}.onnx")).graph
        self.assertNotIn("depth_ln.bias", {i.name for i in g.initializer})
        p = self.recover(tmp / "tree", tmp / "rec")
        self.assertEqual(p.returncode, 0, p.stdout[-3000:] + p.stderr[-3000:])
        got, _ = M.load_ckpt(tmp / "rec/etpnav" / f"{stem}.pt")
        self.assertTrue(torch.equal(got.depth_ln.bias, got.rgb_ln.bias))
        self.assertTrue(torch.equal(got.depth_ln.bias, m2.rgb_ln.bias.half().float()))

    def test_a_float32_export_recovers_exactly(self):
        stem = "planner"
        tmp = self.tmp / "fp32"
        p = self.export(self.tmp / "ckpt", tmp / "tree", "--fp32")
        self.assertEqual(p.returncode, 0, p.stderr[-3000:])
        p = self.recover(tmp / "tree", tmp / "rec")
        self.assertEqual(p.returncode, 0, p.stdout[-3000:] + p.stderr[-3000:])
        got, _ = M.load_ckpt(tmp / "rec/etpnav" / f"{stem}.pt")
        for k, v in self.orig[stem][1].state_dict().items():  # float32 weights: no rounding to undo
            self.assertTrue(torch.equal(got.state_dict()[k], v), k)

    def test_a_file_without_its_architecture_is_refused_and_nothing_is_written(self):
        import onnx
        tree = self.tmp / "noarch"
        shutil.copytree(self.tmp / "tree", tree, symlinks=True)
        f = tree / "etpnav/planner.onnx"
        m = onnx.load(str(f))
        keep = [q for q in m.metadata_props if q.key != "vln.arch"]
        del m.metadata_props[:]
        m.metadata_props.extend(keep)
        onnx.save(m, str(f))
        p = self.recover(tree, self.tmp / "noarch-out")
        self.assertNotEqual(p.returncode, 0)
        self.assertIn("planner.onnx: no vln.arch metadata", p.stderr)
        self.assertNotIn("Traceback", p.stderr)
        self.assertFalse((self.tmp / "noarch-out").exists())


class SmokeChain(unittest.TestCase):
    def test_all_stages_and_the_export_on_fakes(self):
        import json
        import os
        p = subprocess.run([sys.executable, str(HERE / "train_models.py"), "all", "--smoke"], capture_output=True, text=True)
        self.assertEqual(p.returncode, 0, p.stdout[-4000:] + p.stderr[-4000:])
        base = HERE.parent / "target/train-smoke"
        out = base / "models"
        homes = M.file_homes()
        for folder, files in M.FOLDERS.items():
            d = out / folder
            self.assertEqual(sorted(f.stem for f in d.glob("*.onnx")), sorted(files), folder)
            for stem, src in files.items():
                f = d / f"{stem}.onnx"
                home = homes[(src, stem)]
                if home == folder:
                    self.assertFalse(f.is_symlink(), f)
                else:  # relative, one hop, to the real file
                    self.assertEqual(os.readlink(f), f"../{home}/{stem}.onnx", f)
                    self.assertFalse((d / os.readlink(f)).is_symlink(), f)
                if stem in M.TOKENIZER_STEMS:
                    self.assertTrue((d / f"{stem}.tokenizer.json").is_file(), f"{folder}/{stem}")
        for stem in M.TOKENIZER_STEMS:
            self.assertFalse((out / "shared" / f"{stem}.tokenizer.json").is_symlink(), stem)
        import onnx
        m = onnx.load(str(out / "etpnav/planner.onnx"))
        self.assertTrue(any(i.data_type == onnx.TensorProto.FLOAT16 for i in m.graph.initializer))
        self.assertTrue({p.key: p.value for p in m.metadata_props}["vln.weights"].startswith("float16"))
        logs = base / "logs"
        for stage in ("encoders", "waypoints", "fild_waypoints", "planner.round0", "planner.round1"):
            self.assertTrue((logs / f"{stage}.jsonl").is_file(), stage)
            self.assertTrue((base / f"plots/{stage}.png").is_file(), stage)
        times = json.loads((logs / "times.json").read_text())
        self.assertLessEqual({"encoders", "waypoints", "fild_waypoints", "planner.round0", "planner.round1", "train_models.all"},
                             set(times))
        val = json.loads((logs / "planner_val_seen.json").read_text())
        for tag in ("planner.round0", "planner.round1"):
            self.assertEqual(set(val[tag]["sets"]), set(M.PLANNER_SETS), tag)
            for r in val[tag]["sets"].values():
                self.assertIsNotNone(r["val_seen_acc"])
        self.assertTrue(val["planner.round1"]["warm_start"])
        for st, stems in M.SETS.items():
            for stem in stems:
                self.assertTrue((base / f"ckpt/{st}/{stem}.pt").is_file(), f"{st}/{stem}")
                self.assertTrue((base / f"ckpt/last/{st}/{stem}.pt").is_file(), f"{st}/{stem}")
        self.assertIn("vln models check", p.stdout)


class AllWithDataCommands(unittest.TestCase):
    """`train_models.py all` outside --smoke: vln's data commands (here vlntrain/fake_vln.py in
    the binary's place), in the documented order, with markers, then every stage on what they
    wrote, a DAgger round included."""

    @classmethod
    def setUpClass(cls):
        cls.tmp = Path(tempfile.mkdtemp())
        cls.vln = cls.tmp / "vln"
        cls.vln.write_text(f"#!/bin/sh\nexec {sys.executable} {HERE / 'vlntrain/fake_vln.py'} \"$@\"\n")
        cls.vln.chmod(0o755)
        cls.log = cls.tmp / "vln.log"
        budgets = ["clip=2", "dinov2=2", "semantic_encoder=2", "depth_encoder=2", "landmark_scorer=2",
                   "landmark_panoramas=4", "waypoints=2", "planner=2"]
        cls.args = ["all", "--vln", str(cls.vln), "--data", str(cls.tmp / "data"), "--out", str(cls.tmp / "models"),
                    "--plots", str(cls.tmp / "plots"), "--arch", "tiny", "--eval-every", "1", "--dagger", "1",
                    "--lr", "planner=5e-4", *[x for b in budgets for x in ("--budget", b)]]
        env = dict(os.environ, FAKE_VLN_LOG=str(cls.log))
        cls.p = subprocess.run([sys.executable, str(HERE / "train_models.py"), *cls.args], capture_output=True, text=True, env=env)
        cls.chain = cls.calls(cls) if cls.log.is_file() else []

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp)

    def calls(self):
        import json
        return [json.loads(x) for x in self.log.read_text().splitlines()]

    def test_the_planner_rate_given_is_the_rate_recorded(self):
        import json
        self.assertEqual(self.p.returncode, 0, self.p.stdout[-4000:] + self.p.stderr[-4000:])
        val = json.loads((self.tmp / "data/logs/planner_val_seen.json").read_text())
        for tag in ("planner.round0", "planner.round1"):
            self.assertEqual(val[tag]["lr"], 5e-4, tag)

    def test_a_wider_planner_starts_fresh_beside_warm_encoders(self):
        self.assertEqual(self.p.returncode, 0, self.p.stdout[-4000:] + self.p.stderr[-4000:])
        ckpt = self.tmp / "ckpt_wide"
        shutil.rmtree(ckpt, ignore_errors=True)
        shutil.copytree(self.tmp / "data/ckpt", ckpt)
        before = M.read_ckpt(ckpt / "etpnav/text_encoder.pt")
        base = [sys.executable, str(HERE / "train_models.py"), "planner", "--data", str(self.tmp / "data"), "--ckpt", str(ckpt),
                "--logs", str(self.tmp / "logs_wide"), "--plots", str(self.tmp / "plots_wide"), "--arch", "tiny",
                "--eval-every", "1", "--budget", "planner=2", "--sets", "etpnav", "--warm-start", "--no-export",
                "--arch-set", "planner.width=32", "--arch-set", "planner.layers=2"]
        p = subprocess.run(base, capture_output=True, text=True)  # without --fresh the shapes cannot load
        self.assertNotEqual(p.returncode, 0)
        self.assertIn("has architecture", p.stderr)
        self.assertNotIn("Traceback", p.stderr)
        p = subprocess.run(base + ["--fresh", "planner"], capture_output=True, text=True)
        self.assertEqual(p.returncode, 0, p.stdout[-3000:] + p.stderr[-3000:])
        import json
        val = json.loads((self.tmp / "logs_wide/planner_val_seen.json").read_text())
        rec = next(iter(val.values()))
        self.assertEqual((rec["fresh"], rec["arch_overrides"]), (["planner"], {"planner": {"width": 32, "layers": 2}}))
        planner = M.read_ckpt(ckpt / "etpnav/planner.pt")
        self.assertEqual((planner["arch"]["width"], planner["arch"]["layers"]), (32, 2))
        self.assertEqual(planner["state_dict"]["img.weight"].shape[0], 32)
        after = M.read_ckpt(ckpt / "etpnav/text_encoder.pt")
        self.assertEqual(after["arch"], before["arch"])  # warm-started, trained on: same shapes, new weights
        self.assertTrue(any(not torch.equal(after["state_dict"][k], v) for k, v in before["state_dict"].items()))
        for bad, msg in (("planner.depth=3", "planner has no size 'depth'"), ("plannr.width=3", "no module 'plannr'"),
                         ("planner.width=wide", "expected planner.width=<int>")):
            p = subprocess.run(base[:3] + ["--data", str(self.tmp / "none"), "--arch-set", bad], capture_output=True, text=True)
            self.assertNotEqual(p.returncode, 0, bad)
            self.assertIn(msg, p.stderr, bad)

    def test_an_unknown_name_or_a_bad_value_is_refused(self):
        p = subprocess.run([sys.executable, str(HERE / "train_models.py"), "planner", "--data", str(self.tmp / "none"),
                            "--lr", "plannr=1e-3"], capture_output=True, text=True)
        self.assertNotEqual(p.returncode, 0)
        self.assertIn("--lr plannr: no such rate", p.stderr)
        for flag, bad in (("--lr", "planner"), ("--lr", "planner=fast"), ("--budget", "planner=1.5")):
            p = subprocess.run([sys.executable, str(HERE / "train_models.py"), "planner", "--data", str(self.tmp / "none"),
                                flag, bad], capture_output=True, text=True)
            self.assertNotEqual(p.returncode, 0, bad)
            self.assertIn(f"{flag} {bad}: expected", p.stderr, bad)
            self.assertNotIn("Traceback", p.stderr, bad)

    def test_the_chain_runs_the_data_commands_in_order(self):
        self.assertEqual(self.p.returncode, 0, self.p.stdout[-4000:] + self.p.stderr[-4000:])
        calls = self.chain
        argv = [c["argv"] for c in calls]
        kinds = [a[0] if a[0] == "synth" else f"{a[1]}:{a[a.index('--prefix') + 1]}" for a in argv]
        self.assertEqual(kinds, ["synth", "views:train", "views:bundled", "waypoints:train", "waypoints:bundled",
                                 "steps:r2r-ce-train-0", "steps:rxr-ce-train-0", "steps:r2r-ce-bundledtrain-0",
                                 "steps:r2r-ce-val_seen-0", "steps:r2r-ce-train-1", "steps:rxr-ce-train-1",
                                 "steps:r2r-ce-bundledtrain-1", "steps:r2r-ce-val_seen-1"])
        data, models = self.tmp / "data", self.tmp / "models"
        self.assertEqual(argv[0], ["synth", "--plan", "configs/synth_train.toml", "--out", str(data / "episodes")])
        self.assertEqual(argv[2], ["train-data", "views", "--plan", "configs/synth.toml", "--scenes", "episodes/scenes",
                                   "--splits", "r2r-ce/train", "--per-scene", "16", "--prefix", "bundled", "--out", str(data / "views")])
        self.assertEqual(argv[3][argv[3].index("--models") + 1], str(models / "shared"))
        self.assertEqual(argv[3][argv[3].index("--per-scene") + 1], "100")
        for a, c in zip(argv[5:9], calls[5:9]):  # round 0: the oracle, the waypoint features, the ETPNav folder
            self.assertEqual(a[a.index("--models") + 1], str(models / "etpnav"))
            self.assertIn("--waypoint-features", a)
            self.assertEqual(a[a.index("--policy") + 1], "oracle")
            # the waypoint predictor and (untrained) text_encoder_rxr are there before round 0
            self.assertLessEqual({"waypoint_predictor.onnx", "text_encoder_rxr.onnx", "text_encoder_rxr.tokenizer.json",
                                  "semantic_encoder.onnx", "landmark_scorer.onnx"}, set(c["models_files"]))
        self.assertEqual(argv[5][argv[5].index("--episodes") + 1], str(data / "episodes/r2r-ce/train.mcap"))
        self.assertEqual(argv[7][argv[7].index("--episodes") + 1], "episodes/r2r-ce/train.mcap")
        for a in argv[9:]:
            self.assertNotIn("--waypoint-features", a)
            self.assertEqual(a[a.index("--policy") + 1:a.index("--policy") + 4], ["dagger", "--beta", "0.5"])
        for d, prefixes in (("views", ["train", "bundled"]), ("waypoints", ["train", "bundled"]),
                            ("steps", ["r2r-ce-train-0", "r2r-ce-val_seen-1"])):
            for pre in prefixes:
                self.assertTrue((data / d / f"{pre}.done").is_file(), f"{d}/{pre}")
        import json
        times = json.loads((data / "logs/times.json").read_text())
        self.assertIn("data.views.train", times)
        self.assertIn("data.steps.r2r-ce-val_seen-1", times)
        self.assertLessEqual({"encoders", "waypoints", "fild_waypoints", "planner.round0", "planner.round1"}, set(times))
        placeholder = json.loads({p.key: p.value for p in __import__("onnx").load(str(models / "etpnav/planner.onnx")).metadata_props}["vln.trained"])
        self.assertNotIn("placeholder", placeholder)  # the planner stage replaced the untrained files
        self.assertIn("summary (wall time)", self.p.stdout)

    def test_done_datasets_are_skipped_and_unfinished_ones_redone(self):
        self.assertEqual(self.p.returncode, 0, self.p.stdout[-2000:] + self.p.stderr[-2000:])
        import argparse
        import train_models as TM
        from vlntrain.logs import Times
        data = self.tmp / "data"
        a = argparse.Namespace(vln=str(self.vln), data=data, out=self.tmp / "models", beta=0.5)
        os.environ["FAKE_VLN_LOG"] = str(self.log)
        summary = []
        d = TM.Data(a, Times(data / "logs/times.json"), summary)
        n = len(self.calls())
        d.synth(), d.views(), d.waypoints(), d.steps(0), d.steps(1)
        self.assertEqual(len(self.calls()), n)  # everything done already
        self.assertTrue(all(note == "skipped (done)" for _, _, note in summary))
        (data / "views/train.done").unlink()
        stale = data / "views/train-0007.safetensors"
        stale.write_bytes(b"partial")
        d.views()
        self.assertFalse(stale.exists())
        self.assertEqual(len(self.calls()), n + 1)
        self.assertTrue((data / "views/train.done").is_file())


if __name__ == "__main__":
    unittest.main()
