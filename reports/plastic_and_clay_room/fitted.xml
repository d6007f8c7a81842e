<?xml version="1.0" encoding="utf-8"?>
<!-- plastic_and_clay_room.xml with fitted materials replaced by phongval_phong (classic): blue_plastic, clay, walls -->
<scene version="3.0.0">
    <path value="../../reference_scenes" />
    <integrator type="path">
        <integer name="max_depth" value="6" />
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="65" />
        <transform name="to_world">
            <lookat origin="0, 2, 2.9" target="0, 0.9, 0" up="0, 1, 0" />
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="2048" />
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="320" />
            <integer name="height" value="240" />
            <rfilter type="box" />
        </film>
    </sensor>
    <bsdf type="twosided" id="walls">
        <bsdf type="phongval_phong">
            <rgb name="k_d" value="0.3588581974345634, 0.3573059655105988, 0.3606599537228454" />
            <rgb name="k_s" value="0.011912847837155344, 0.011143717982016096, 0.01001847514701375" />
            <float name="n" value="0.24684268265056303" />
            <string name="variant" value="classic" />
        </bsdf>
    </bsdf>
    <shape type="cube" id="room">
        <transform name="to_world">
            <scale x="3" y="2" z="3" />
            <translate y="2" />
        </transform>
        <ref id="walls" />
    </shape>
    <bsdf type="phongval_phong" id="clay">
        <rgb name="k_d" value="0.31216793792014086, 0.22410955549679726, 0.13633389627859405" />
        <rgb name="k_s" value="0.03473077656272205, 0.024357804044735455, 0.013650324149905713" />
        <float name="n" value="0.28650384850181104" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="sphere" id="clay_ball">
        <point name="center" value="-0.95, 0.7, 0" />
        <float name="radius" value="0.7" />
        <ref id="clay" />
    </shape>
    <bsdf type="phongval_phong" id="blue_plastic">
        <rgb name="k_d" value="0.11654509239420842, 0.1576139133570758, 0.2798412030138054" />
        <rgb name="k_s" value="0.1378618922851932, 0.14281703067509946, 0.15758706668273786" />
        <float name="n" value="13.170320497206548" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="sphere" id="plastic_ball">
        <point name="center" value="0.95, 0.7, 0" />
        <float name="radius" value="0.7" />
        <ref id="blue_plastic" />
    </shape>
    <emitter type="point" id="lamp">
        <point name="position" value="0.5, 3.5, 1.5" />
        <rgb name="intensity" value="20, 20, 20" />
    </emitter>
</scene>
