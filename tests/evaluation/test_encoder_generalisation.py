"""The encoder comparison's table names each checkpoint so that two runs' ``encoder`` files stay apart."""

from evaluation.encoder_generalisation import checkpoint_labels, table


def test_checkpoints_with_one_file_name_are_told_apart_by_their_folders():
    labels = checkpoint_labels(["runs/t05/encoder", "runs/t07/encoder", "packaged/semantic_encoder"])
    assert labels == {"runs/t05/encoder": "t05/encoder", "runs/t07/encoder": "t07/encoder",
                      "packaged/semantic_encoder": "packaged/semantic_encoder"}
    assert checkpoint_labels(["a/encoder", "b/other"]) == {"a/encoder": "encoder", "b/other": "other"}


def test_table_heads_each_column_with_its_checkpoint_and_set():
    row = {"positive_cos": 0.99, "copy": 0.5}
    head = table({"a/encoder": {"held-out bodies": row}, "b/encoder": {"held-out bodies": row}}).splitlines()[0]
    assert head == "| statistic | a/encoder, held-out bodies | b/encoder, held-out bodies |"
