"""The legacy shim: run a 2017-era RoboND solution unchanged on today's numpy and OpenCV.

``python -m roversim --grade OUT --server CMD --legacy`` puts this folder first on the server's
``PYTHONPATH``, so Python imports this file at start-up (``site`` imports ``sitecustomize``). It
does exactly two things, and changes no decision of the solution:

* numpy >= 1.24 removed the aliases ``np.float`` and ``np.int`` (they were the builtins
  ``float`` and ``int``); they are put back as those builtins when missing.
* OpenCV 5's ``cv2.putText`` draws on 8-bit images only, and the starter's
  ``create_output_images`` writes its text on a float32 map; ``cv2.putText`` is wrapped so that
  on a float image it draws the text on an 8-bit canvas and blends the colour given into the
  float image by the coverage drawn there: the same values the text gets on an 8-bit image.
  8-bit images go straight to OpenCV.

Nothing else is patched. A solution whose environment has neither package is left alone.
"""


def _restore_numpy_aliases() -> None:
    try:
        import numpy
    except ImportError:
        return
    for name, builtin in (("float", float), ("int", int)):
        if name not in numpy.__dict__:
            setattr(numpy, name, builtin)


def _put_text_on_float_images() -> None:
    try:
        import cv2
        import numpy
    except ImportError:
        return
    original = cv2.putText
    if getattr(original, "_legacy_shim", False):
        return

    def putText(img, text, org, fontFace, fontScale, color, thickness=1, lineType=8,
                bottomLeftOrigin=False):
        if not (isinstance(img, numpy.ndarray) and img.dtype.kind == "f"):
            return original(img, text, org, fontFace, fontScale, color, thickness, lineType,
                            bottomLeftOrigin)
        # Where the text goes, drawn in white on black; then the colour blended in by coverage.
        canvas = numpy.zeros(img.shape[:2], numpy.uint8)
        original(canvas, text, org, fontFace, fontScale, 255, thickness, lineType,
                 bottomLeftOrigin)
        alpha = canvas.astype(img.dtype) / 255.0
        channels = 1 if img.ndim == 2 else img.shape[2]
        given = [float(c) for c in (color if hasattr(color, "__len__") else (color,))]
        colour = numpy.asarray((given + [0.0] * channels)[:channels], dtype=img.dtype)
        if img.ndim == 2:
            img[...] = img * (1 - alpha) + colour[0] * alpha
        else:
            img[...] = img * (1 - alpha[..., None]) + colour * alpha[..., None]
        return img

    putText._legacy_shim = True
    putText.__doc__ = original.__doc__
    cv2.putText = putText


_restore_numpy_aliases()
_put_text_on_float_images()
