"""Entry points outside the control law: `wmm bench control|scaling` (control.py) and
`wmm demo` (demo.py). They import vdc_core; vdc_core never imports them."""
