"""The F5 page (procedures), all in one place: ``model`` (option fields, the running
procedure as the TUI mirrors it, no Textual), ``screen`` (the page), ``flows`` (start,
resume, abort, inputs, report: the operations the page's keys run), ``dialogs`` (the
input dialogs), ``activate`` (the calibration diff), ``weigh_form`` (the weigh-scale entry form, θ preview) and ``scatter``
(the calibration fit and θ plots)."""
