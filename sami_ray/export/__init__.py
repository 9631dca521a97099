"""A trained run taken away: its acting step as an ONNX file (``onnx_file``) and its replay log as a
Minari dataset (``minari_dataset``); ``commands`` holds ``sami-ray export`` and ``sami-ray dataset``."""


class ExportError(ValueError):
    """A bad input to export or dataset (a format, an output path, a damaged replay log). One line."""
